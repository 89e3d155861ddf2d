"""The Stable-Baselines3 side of ``benchmarks/compare.py``: one SB3 A2C run with rl-baselines3-zoo's
settings, in its own process, its numbers written as JSON.

    python benchmarks/sb3_a2c.py solve --env CartPole-v1 --seed 0 --out run.json
    python benchmarks/sb3_a2c.py sps --env Acrobot-v1 --steps 100000 --out run.json

``solve``: train until a deterministic ``--eval-episodes``-episode evaluation (every
``--eval-every`` env steps, on ``--eval-envs`` separate envs) has a mean >= ``--stop-return``, or
until ``--budget`` env steps (default: the zoo's n_timesteps). It mirrors rlgrad's default
evaluation: ``EvalCallback`` with ``StopTrainingOnRewardThreshold``; SB3 calls a callback once per
``VecEnv.step``, that is every ``n_envs`` env steps, so its ``eval_freq`` is
``eval_every // n_envs``. ``sps``: train ``--steps`` env steps, no evaluation, and time
``model.learn()`` alone.

Needs stable-baselines3 (``pip install 'rlgrad[bench]'``); rlgrad itself never imports it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

# rl-baselines3-zoo hyperparams/a2c.yml (LunarLander-v2 there; gymnasium 1.x has v3). Every other
# argument is SB3's A2C default: RMSprop (alpha 0.99, eps 1e-5) lr 7e-4, n_steps 5, gamma 0.99,
# gae_lambda 1.0, vf_coef 0.5, max_grad_norm 0.5, MlpPolicy = separate 64-64 tanh actor and critic.
ZOO = {
    "CartPole-v1": {"n_envs": 8, "n_timesteps": 500_000, "normalize": False, "kwargs": {"ent_coef": 0.0}},
    "Acrobot-v1": {"n_envs": 16, "n_timesteps": 500_000, "normalize": True, "kwargs": {"ent_coef": 0.0}},
    "LunarLander-v3": {"n_envs": 8, "n_timesteps": 200_000, "normalize": False,
                       "kwargs": {"gamma": 0.995, "n_steps": 5, "learning_rate": "lin_0.00083", "ent_coef": 0.00001}},
    # gSDE exploration; RMSprop is SB3's A2C default (use_rms_prop), so is normalize_advantage False.
    "Pendulum-v1": {"n_envs": 8, "n_timesteps": 1_000_000, "normalize": True,
                    "kwargs": {"ent_coef": 0.0, "max_grad_norm": 0.5, "n_steps": 8, "gae_lambda": 0.9, "vf_coef": 0.4,
                               "gamma": 0.9, "learning_rate": "lin_7e-4", "use_sde": True,
                               "policy_kwargs": {"log_std_init": -2, "ortho_init": False}}},
}
EVAL_SEED_OFFSET = 1_000_003  # the eval envs' seeds, apart from the training envs'


def linear_schedule(initial: float):
    """rl-zoo's ``lin_<lr>``: from ``initial`` down to 0 at the end of ``learn()``."""
    return lambda progress_remaining: progress_remaining * initial


def zoo_kwargs(env_id: str) -> dict:
    kwargs = dict(ZOO[env_id]["kwargs"])
    lr = kwargs.get("learning_rate")
    if isinstance(lr, str) and lr.startswith("lin_"):
        kwargs["learning_rate"] = linear_schedule(float(lr[len("lin_"):]))
    return kwargs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=("solve", "sps"))
    parser.add_argument("--env", default="CartPole-v1", choices=sorted(ZOO))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--budget", type=int, default=None, help="solve: env steps at most (default: the zoo's)")
    parser.add_argument("--steps", type=int, default=100_000, help="sps: env steps to train")
    parser.add_argument("--stop-return", type=float, default=475.0)
    parser.add_argument("--eval-every", type=int, default=5000, help="env steps between evaluations")
    parser.add_argument("--eval-episodes", type=int, default=20)
    parser.add_argument("--eval-envs", type=int, default=20,
                        help="eval envs stepped together (rlgrad: min(episodes, 64), one episode each)")
    parser.add_argument("--threads", type=int, default=0, help="torch threads; 0: torch's default (SB3's and rl-zoo's)")
    parser.add_argument("--out", type=Path, required=True, help="where the JSON result goes")
    args = parser.parse_args()

    import torch
    from stable_baselines3 import A2C
    from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnRewardThreshold
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    if args.threads > 0:
        torch.set_num_threads(args.threads)
    zoo = ZOO[args.env]
    n_envs = zoo["n_envs"]
    env = make_vec_env(args.env, n_envs=n_envs, seed=args.seed)  # DummyVecEnv of Monitor-wrapped envs (rl-zoo's)
    if zoo["normalize"]:
        env = VecNormalize(env, gamma=zoo["kwargs"].get("gamma", 0.99))
    model = A2C("MlpPolicy", env, seed=args.seed, device="cpu", verbose=0, **zoo_kwargs(args.env))

    callback, eval_cb = None, None
    if args.mode == "solve":
        total = args.budget if args.budget is not None else zoo["n_timesteps"]
        eval_env = make_vec_env(args.env, n_envs=args.eval_envs, seed=args.seed + EVAL_SEED_OFFSET)
        if zoo["normalize"]:  # rl-zoo's eval env: the training statistics, synced by EvalCallback, frozen
            eval_env = VecNormalize(eval_env, training=False, norm_reward=False)
        stop = StopTrainingOnRewardThreshold(reward_threshold=args.stop_return, verbose=0)
        eval_cb = EvalCallback(eval_env, callback_on_new_best=stop, n_eval_episodes=args.eval_episodes,
                               eval_freq=max(args.eval_every // n_envs, 1), deterministic=True, verbose=0, warn=False)
        callback = eval_cb
    else:
        total = args.steps

    start = time.perf_counter()
    model.learn(total_timesteps=total, callback=callback)
    learn_seconds = time.perf_counter() - start

    steps = int(model.num_timesteps)
    solved = eval_cb is not None and eval_cb.best_mean_reward >= args.stop_return
    result = {
        "side": "sb3",
        "mode": args.mode,
        "env": args.env,
        "seed": args.seed,
        "n_envs": n_envs,
        "budget": total,
        "env_steps": steps,
        "solved": solved,
        "solved_at_step": steps if solved else None,  # training stops at the evaluation that solved it
        "best_eval_return": None if eval_cb is None else float(eval_cb.best_mean_reward),
        "final_eval_return": None if eval_cb is None else float(eval_cb.last_mean_reward),
        "evaluations": 0 if eval_cb is None else eval_cb.n_calls // eval_cb.eval_freq,
        "learn_seconds": learn_seconds,
        "sps": steps / learn_seconds,
        "torch_threads": torch.get_num_threads(),
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    env.close()


if __name__ == "__main__":
    main()
