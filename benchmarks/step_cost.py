"""The cost of one PPO gradient step, autograd's gradient against the one by hand (rlgrad.analytic).

One step as the learner takes it: zero the gradient buffer, the loss and its gradient, global
gradient clipping, Adam. Three shapes, the zoo presets' minibatches: LunarLander (64 rows, 8
observations, 4 actions, separate 64-64 tanh networks), CartPole (256 rows, 4 observations, 2
actions, the same networks) and HalfCheetah (64 rows, 17 observations, 6 Gaussian actions,
separate 256-256 ReLU networks). The two gradients alternate, ``--repeats`` rounds of ``--steps``
steps each (one torch thread); the medians are printed, in microseconds per step.

    python benchmarks/step_cost.py
    python benchmarks/step_cost.py --repeats 9 --steps 500
"""

from __future__ import annotations

import argparse
import statistics
import time

import gymnasium as gym
import torch

from rlgrad import losses
from rlgrad.analytic import AnalyticPPO
from rlgrad.build import build_optimizer, build_policy, seed_everything
from rlgrad.config.compose import compose_config
from rlgrad.config.validate import load_config

SHAPES = {  # name: (rows, observation size, action space, model overrides)
    "LunarLander, 64 rows": (64, 8, gym.spaces.Discrete(4), ()),
    "CartPole, 256 rows": (256, 4, gym.spaces.Discrete(2), ()),
    "HalfCheetah, 64 rows, 256-256 ReLU": (64, 17, gym.spaces.Box(-1.0, 1.0, (6,)),
                                           ("model.hidden=[256,256]", "model.activation=relu")),
}


def stepper(rows: int, obs_dim: int, action_space: gym.Space, overrides: tuple[str, ...], by_hand: bool):
    """``(step, optimizer)``: one gradient step of a fresh policy on a fixed random minibatch, as a function."""
    config = load_config(compose_config("algo=ppo", *overrides))
    seed_everything(0)
    policy = build_policy(config.model, gym.spaces.Box(-10.0, 10.0, (obs_dim,)), action_space, config.algo)
    optimizer = build_optimizer(config.algo, policy.parameters())
    analytic = AnalyticPPO.for_policy(policy)
    assert analytic is not None
    g = torch.Generator().manual_seed(1)
    obs = torch.randn(rows, obs_dim, generator=g)
    with torch.no_grad():
        dist, values = policy(obs)
        actions = dist.sample(g)
        old_log_probs = dist.log_prob(actions) + 0.1 * torch.randn(rows, generator=g)
    batch = (obs, actions, old_log_probs, values, torch.randn(rows, generator=g), torch.randn(rows, generator=g),
             torch.full((rows,), 1.0 / rows))
    coefficients = (0.2, None, 0.5, 0.01)  # clip_range, clip_range_vf, value_coef, entropy_coef

    def step() -> None:
        optimizer.zero_grad()
        if by_hand:
            analytic(*batch, *coefficients)
        else:
            o, a, old, v, targets, advantages, weights = batch
            dist, values = policy(o)
            terms = losses.ppo_loss(dist.log_prob(a), old, dist.entropy(), values, v, targets, advantages, weights,
                                    *coefficients)
            terms["loss"].backward()
        optimizer.clip_grad_norm(0.5)
        optimizer.step()

    return step, optimizer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=300)
    args = parser.parse_args()
    torch.set_num_threads(1)
    print("| minibatch | autograd (µs) | by hand (µs) | by hand / autograd |\n|---|---|---|---|")
    for name, shape in SHAPES.items():
        steps = {kind: stepper(*shape, by_hand=kind == "by hand")[0] for kind in ("autograd", "by hand")}
        times: dict[str, list[float]] = {kind: [] for kind in steps}
        for step in steps.values():  # warm-up
            for _ in range(20):
                step()
        for _ in range(args.repeats):
            for kind, step in steps.items():
                start = time.perf_counter()
                for _ in range(args.steps):
                    step()
                times[kind].append((time.perf_counter() - start) / args.steps * 1e6)
        auto, hand = statistics.median(times["autograd"]), statistics.median(times["by hand"])
        print(f"| {name} | {auto:,.0f} | {hand:,.0f} | {hand / auto:.2f} |", flush=True)


if __name__ == "__main__":
    main()
