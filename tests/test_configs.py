"""Every config in configs/ composes through Hydra and builds into a runnable trainer."""

from pathlib import Path

import pytest

from conftest import CONFIG_DIR, compose_config
from rlgrad.config import load_config
from rlgrad.train import Trainer


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


ALGOS = [a for a in options("algo") if a != "da2c"]  # da2c builds worker processes: see test_distributed
ENVS = options("env")


def test_groups_are_not_empty():
    assert {"reinforce", "a2c", "nstep"} <= set(options("algo"))
    assert {"cartpole", "acrobot", "pendulum", "gridworld"} <= set(ENVS)
    assert {"mlp", "actor_critic"} <= set(options("model"))
    assert "smoke" in options("experiment")


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("algo", ALGOS)
def test_every_algo_env_pair_builds(algo, env, tmp_path: Path):
    config = load_config(compose_config(f"algo={algo}", f"env={env}", "experiment=smoke"))
    trainer = Trainer(config, tmp_path)
    try:
        assert trainer.policy.has_critic == (algo != "reinforce")
        assert config.env.solved is not None, f"env={env} needs a solved threshold for stop_return=solved"
    finally:
        trainer.close()


def test_default_is_a2c_on_cartpole_with_the_two_headed_model():
    config = load_config(compose_config())
    assert (config.algo.name, config.env.id, config.model.name) == ("a2c", "CartPole-v1", "actor_critic")
    assert config.model.shared and config.model.critic


def test_reinforce_defaults_are_the_books():
    config = load_config(compose_config("algo=reinforce"))
    assert config.model.hidden == [150] and config.model.activation == "leaky_relu"
    assert (config.algo.optimizer, config.algo.lr, config.algo.gamma) == ("adam", 0.0009, 0.99)
    assert config.env.num_envs == 1 and config.algo.episodes_per_update == 1


def test_command_line_overrides_win_over_algo_defaults():
    config = load_config(compose_config("algo=reinforce", "env.num_envs=4", "model=actor_critic", "model.critic=false"))
    assert config.env.num_envs == 4 and config.model.name == "actor_critic"


def test_seed_zero_is_kept():
    assert load_config(compose_config("seed=0")).seed == 0


def test_stop_return_solved_uses_env_threshold():
    from rlgrad.config import resolve_stop_return

    assert resolve_stop_return(load_config(compose_config("stop_return=solved"))) == 475.0
    assert resolve_stop_return(load_config(compose_config("env=acrobot", "stop_return=solved"))) == -100.0
    assert resolve_stop_return(load_config(compose_config("stop_return=300"))) == 300.0
