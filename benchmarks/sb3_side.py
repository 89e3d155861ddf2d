"""The Stable-Baselines3 side of ``benchmarks/compare.py``: one SB3 run (A2C or PPO) with
rl-baselines3-zoo's settings, in its own process, its numbers written as JSON.

    python benchmarks/sb3_side.py solve --env CartPole-v1 --seed 0 --out run.json
    python benchmarks/sb3_side.py sps --env Acrobot-v1 --steps 100000 --out run.json
    python benchmarks/sb3_side.py solve --algo ppo --env CartPole-v1 --seed 0 --out run.json
    python benchmarks/sb3_side.py sps --algo ppo_lstm --env CartPoleNoVel-v1 --steps 20000 --out run.json
    python benchmarks/sb3_side.py versions --out versions.json

``--algo a2c | ppo | ppo_lstm`` (default a2c): the zoo's ``hyperparams/a2c.yml``, ``ppo.yml`` or
``ppo_lstm.yml`` (sb3-contrib's RecurrentPPO) settings for ``--env`` (the table ``ZOO`` below). ``solve``: train until a deterministic
``--eval-episodes``-episode evaluation (every ``--eval-every`` env steps, on ``--eval-envs``
separate envs) has a mean >= ``--stop-return``, or until ``--budget`` env steps (default: the
zoo's n_timesteps). It mirrors rlgrad's default evaluation: ``EvalCallback`` with
``StopTrainingOnRewardThreshold``; SB3 calls a callback once per ``VecEnv.step``, that is every
``n_envs`` env steps, so its ``eval_freq`` is ``eval_every // n_envs``. ``sps``: train ``--steps``
env steps, no evaluation, and time ``model.learn()`` alone. ``versions``: the versions of SB3,
torch, gymnasium and numpy in this interpreter (it fails where SB3 is not installed).

Needs stable-baselines3, which rlgrad itself never imports: ``make bench-venv`` creates
``.venv-bench`` (the lock plus SB3, apart from ``.venv``), and compare.py runs this script with
``.venv-bench/bin/python`` when it exists (``compare.py --sb3-python PATH`` names another).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import platform
import sys
import time
from pathlib import Path

# The policy of every ppo_lstm.yml entry below: an LSTM of 64 units for the actor and one for the
# critic, then a ReLU layer of 64 each, torch's default initialization.
ZOO_LSTM_POLICY = {"ortho_init": False, "activation_fn": "relu", "lstm_hidden_size": 64, "enable_critic_lstm": True,
                   "net_arch": {"pi": [64], "vf": [64]}}
# rl-baselines3-zoo hyperparams/<algo>.yml (LunarLander-v2 there; gymnasium 1.x has v3). Every other
# argument is SB3's default, and MlpPolicy is separate 64-64 tanh actor and critic networks.
ZOO = {
    # A2C's defaults: RMSprop (alpha 0.99, eps 1e-5) lr 7e-4, n_steps 5, gamma 0.99, gae_lambda 1.0,
    # vf_coef 0.5, max_grad_norm 0.5.
    "a2c": {
        "CartPole-v1": {"n_envs": 8, "n_timesteps": 500_000, "normalize": False, "kwargs": {"ent_coef": 0.0}},
        "Acrobot-v1": {"n_envs": 16, "n_timesteps": 500_000, "normalize": True, "kwargs": {"ent_coef": 0.0}},
        "LunarLander-v3": {"n_envs": 8, "n_timesteps": 200_000, "normalize": False,
                           "kwargs": {"gamma": 0.995, "n_steps": 5, "learning_rate": "lin_0.00083",
                                      "ent_coef": 0.00001}},
        # gSDE exploration; RMSprop is SB3's A2C default (use_rms_prop), so is normalize_advantage False.
        "Pendulum-v1": {"n_envs": 8, "n_timesteps": 1_000_000, "normalize": True,
                        "kwargs": {"ent_coef": 0.0, "max_grad_norm": 0.5, "n_steps": 8, "gae_lambda": 0.9,
                                   "vf_coef": 0.4, "gamma": 0.9, "learning_rate": "lin_7e-4", "use_sde": True,
                                   "policy_kwargs": {"log_std_init": -2, "ortho_init": False}}},
    },
    # PPO's defaults: Adam (eps 1e-5) lr 3e-4, n_steps 2048, batch_size 64, n_epochs 10, gamma 0.99,
    # gae_lambda 0.95, clip_range 0.2, no value clipping, advantages normalized per minibatch,
    # vf_coef 0.5, max_grad_norm 0.5, no target_kl.
    "ppo": {
        "CartPole-v1": {"n_envs": 8, "n_timesteps": 100_000, "normalize": False,
                        "kwargs": {"n_steps": 32, "batch_size": 256, "gae_lambda": 0.8, "gamma": 0.98, "n_epochs": 20,
                                   "ent_coef": 0.0, "learning_rate": "lin_0.001", "clip_range": "lin_0.2"}},
        "LunarLander-v3": {"n_envs": 16, "n_timesteps": 1_000_000, "normalize": False,
                           "kwargs": {"n_steps": 1024, "batch_size": 64, "gae_lambda": 0.98, "gamma": 0.999,
                                      "n_epochs": 4, "ent_coef": 0.01}},
        # HalfCheetah-v3 there (rlgrad's tuned/ppo_halfcheetah.yaml, as is): separate 256-256 ReLU networks.
        "HalfCheetah-v5": {"n_envs": 1, "n_timesteps": 1_000_000, "normalize": True,
                           "kwargs": {"n_steps": 512, "batch_size": 64, "gamma": 0.98, "learning_rate": 2.0633e-05,
                                      "ent_coef": 0.000401762, "clip_range": 0.1, "n_epochs": 20, "gae_lambda": 0.92,
                                      "max_grad_norm": 0.8, "vf_coef": 0.58096,
                                      "policy_kwargs": {"log_std_init": -2, "ortho_init": False, "activation_fn": "relu",
                                                        "net_arch": {"pi": [256, 256], "vf": [256, 256]}}}},
    },
    # sb3-contrib's RecurrentPPO, rl-zoo's hyperparams/ppo_lstm.yml (its PPO defaults as above).
    "ppo_lstm": {
        "CartPoleNoVel-v1": {"n_envs": 8, "n_timesteps": 100_000, "normalize": {"norm_obs": True, "norm_reward": False},
                             "kwargs": {"n_steps": 32, "batch_size": 256, "gae_lambda": 0.8, "gamma": 0.98,
                                        "n_epochs": 20, "ent_coef": 0.0, "learning_rate": "lin_0.001",
                                        "clip_range": "lin_0.2",
                                        "policy_kwargs": ZOO_LSTM_POLICY}},
        # No batch_size in the zoo's entry: RecurrentPPO's default, 128.
        "PendulumNoVel-v1": {"n_envs": 4, "n_timesteps": 100_000, "normalize": True,
                             "kwargs": {"n_steps": 1024, "gae_lambda": 0.95, "gamma": 0.9, "n_epochs": 10,
                                        "ent_coef": 0.0, "learning_rate": 1e-3, "clip_range": 0.2, "use_sde": True,
                                        "sde_sample_freq": 4,
                                        "policy_kwargs": ZOO_LSTM_POLICY}},
    },
}
# rl-zoo's NoVel envs: the base env with these observation entries set to 0 (rlgrad's MaskVelocity).
MASKED = {"CartPoleNoVel-v1": ("CartPole-v1", (1, 3)), "PendulumNoVel-v1": ("Pendulum-v1", (2,))}
POLICIES = {"a2c": "MlpPolicy", "ppo": "MlpPolicy", "ppo_lstm": "MlpLstmPolicy"}
SCHEDULED = ("learning_rate", "clip_range")  # the keys the zoo may write as lin_<value>
EVAL_SEED_OFFSET = 1_000_003  # the eval envs' seeds, apart from the training envs'


def linear_schedule(initial: float):
    """rl-zoo's ``lin_<value>``: from ``initial`` down to 0 at the end of ``learn()``.

    >>> linear_schedule(0.2)(1.0), linear_schedule(0.2)(0.25)
    (0.2, 0.05)
    """
    return lambda progress_remaining: progress_remaining * initial


def zoo_kwargs(algo: str, env_id: str) -> dict:
    """The SB3 constructor's keyword arguments for the zoo's ``algo`` on ``env_id``, ``lin_<value>``
    strings turned into schedules."""
    kwargs = dict(ZOO[algo][env_id]["kwargs"])
    for name in SCHEDULED:
        value = kwargs.get(name)
        if isinstance(value, str) and value.startswith("lin_"):
            kwargs[name] = linear_schedule(float(value[len("lin_"):]))
    if "policy_kwargs" in kwargs and isinstance(kwargs["policy_kwargs"].get("activation_fn"), str):
        import torch

        policy_kwargs = dict(kwargs["policy_kwargs"])
        policy_kwargs["activation_fn"] = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[policy_kwargs["activation_fn"]]
        kwargs["policy_kwargs"] = policy_kwargs
    return kwargs


def make_envs(env_id: str, n_envs: int, seed: int):
    """SB3's DummyVecEnv of Monitor-wrapped envs (rl-zoo's), a NoVel env's velocities masked."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.env_util import make_vec_env

    if env_id not in MASKED:
        return make_vec_env(env_id, n_envs=n_envs, seed=seed)
    base, indices = MASKED[env_id]

    class MaskVelocity(gym.ObservationWrapper):
        def observation(self, observation):
            observation = np.array(observation, copy=True)
            observation[list(indices)] = 0.0
            return observation

    return make_vec_env(base, n_envs=n_envs, seed=seed, wrapper_class=MaskVelocity)


def versions() -> dict:
    out = {"python": platform.python_version()}
    for name in ("stable-baselines3", "sb3-contrib", "torch", "gymnasium", "numpy"):
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=("solve", "sps", "versions"))
    parser.add_argument("--algo", choices=sorted(ZOO), default="a2c", help="SB3's algorithm (default a2c)")
    parser.add_argument("--env", default="CartPole-v1", help="an env of the algorithm's table (ZOO)")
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
    if args.mode != "versions" and args.env not in ZOO[args.algo]:
        parser.error(f"--env {args.env} is not in the {args.algo} table: choose from {', '.join(ZOO[args.algo])}")
    if importlib.util.find_spec("stable_baselines3") is None:
        sys.exit(f"sb3_side.py: stable-baselines3 is not installed in {sys.executable}: run `make bench-venv` "
                 "(it creates .venv-bench), or name an interpreter that has it with compare.py --sb3-python")
    if args.mode == "versions":
        args.out.write_text(json.dumps(versions(), indent=2) + "\n")
        return

    import torch
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.callbacks import EvalCallback, StopTrainingOnRewardThreshold
    from stable_baselines3.common.vec_env import VecNormalize

    if args.algo in ("a2c", "ppo"):
        model_class: type = {"a2c": A2C, "ppo": PPO}[args.algo]
    else:  # ppo_lstm
        if importlib.util.find_spec("sb3_contrib") is None:
            sys.exit(f"sb3_side.py: sb3-contrib (RecurrentPPO) is not installed in {sys.executable}: run "
                     "`make bench-venv`, which installs it")
        from sb3_contrib import RecurrentPPO

        model_class = RecurrentPPO
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    zoo = ZOO[args.algo][args.env]
    n_envs = zoo["n_envs"]
    env = make_envs(args.env, n_envs, args.seed)
    normalize = zoo["normalize"]
    if normalize:  # True: rl-zoo's VecNormalize defaults; a dict: its arguments (norm_obs, norm_reward)
        env = VecNormalize(env, gamma=zoo["kwargs"].get("gamma", 0.99), **(normalize if isinstance(normalize, dict) else {}))
    model = model_class(POLICIES[args.algo], env, seed=args.seed, device="cpu", verbose=0,
                        **zoo_kwargs(args.algo, args.env))

    callback, eval_cb = None, None
    if args.mode == "solve":
        total = args.budget if args.budget is not None else zoo["n_timesteps"]
        eval_env = make_envs(args.env, args.eval_envs, args.seed + EVAL_SEED_OFFSET)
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
        "algo": args.algo,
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
