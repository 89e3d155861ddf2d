"""Every config in the package composes, validates and fits its env; the Python API and the CLI
compose the same config for the same choices; the configs ship in the wheel."""

import shlex
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
import yaml
from omegaconf import OmegaConf

from conftest import CONFIG_DIR, ROOT, compose_config, run_cli
from rlgrad.build import build_policy
from rlgrad.config.compose import group_options
from rlgrad.config.schema import EnvConfig, key_docs, to_container
from rlgrad.config.validate import load_config, resolve_stop_return, validate
from rlgrad.envs import env_spaces

ALGOS = group_options("algo")
ENVS = group_options("env")


# Games scored without a "solved" return (ALE's and MinAtar's): stop_return=solved says to give a number.
NO_SOLVED_RETURN = {"atari", "minatar"}


def test_groups_are_not_empty():
    assert {"reinforce", "a2c", "nstep", "da2c"} <= set(ALGOS)
    assert {"cartpole", "acrobot", "pendulum", "gridworld"} <= set(ENVS)
    assert {"mlp", "actor_critic"} <= set(group_options("model"))
    assert {"none", "sync", "async"} == set(group_options("parallel"))
    assert "smoke" in group_options("experiment")


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("algo", ALGOS)
def test_the_python_api_composes_what_the_cli_composes(algo, env):
    # A partial mapping names the choices; load_config completes it from the packaged configs.
    from_python = to_container(load_config({"algo": {"name": algo}, "env": {"name": env}}))
    from_overrides = to_container(validate(compose_config(f"algo={algo}", f"env={env}")))
    assert from_python == from_overrides
    if env not in NO_SOLVED_RETURN:
        assert from_python["env"]["solved"] is not None, f"env={env} needs a solved threshold for stop_return=solved"


@pytest.mark.parametrize("algo, env", [("nstep", "acrobot"), ("reinforce", "gridworld"), ("da2c", "cartpole")])
def test_cli_cfg_job_is_the_composed_config(algo, env):
    result = run_cli("train", f"algo={algo}", f"env={env}", "--cfg", "job")
    assert result.returncode == 0, result.stderr
    assert to_container(validate(OmegaConf.create(yaml.safe_load(result.stdout)))) == \
        to_container(load_config({"algo": {"name": algo}, "env": {"name": env}}))


@pytest.mark.parametrize("env", ENVS)
def test_every_env_fits_every_model(env):
    observation_space, action_space = env_spaces(load_config({"env": {"name": env}}).env)
    for model in group_options("model"):
        cfg = load_config({"model": {"name": model}, "env": {"name": env}}).model
        policy = build_policy(cfg, observation_space, action_space)
        assert policy.has_critic == cfg.critic


def test_algorithm_defaults():
    a2c, nstep, reinforce = (load_config({"algo": {"name": a}}) for a in ("a2c", "nstep", "reinforce"))
    assert (a2c.algo.optimizer, a2c.algo.lr, a2c.algo.n_steps, a2c.algo.gae_lambda, a2c.env.num_envs) == \
        ("rmsprop", 0.002, 5, 0.95, 16)
    assert (nstep.algo.n_steps, nstep.algo.gae_lambda, nstep.algo.lr, nstep.env.num_envs) == (10, 1.0, 0.0015, 8)
    # nstep.yaml states only how it differs from a2c: every other algo key is a2c's.
    same = {k: v for k, v in to_container(nstep)["algo"].items() if k not in ("name", "lr", "n_steps", "gae_lambda")}
    assert same == {k: v for k, v in to_container(a2c)["algo"].items() if k in same}
    # The book's REINFORCE: one hidden layer of 150, LeakyReLU, Adam 0.0009, one env.
    assert reinforce.model.hidden == [150] and reinforce.model.activation == "leaky_relu"
    assert (reinforce.algo.optimizer, reinforce.algo.lr, reinforce.algo.gamma) == ("adam", 0.0009, 0.99)
    assert reinforce.env.num_envs == 1 and reinforce.algo.episodes_per_update == 1


def test_default_is_a2c_on_cartpole_with_the_two_headed_model_in_one_process():
    config = load_config()
    assert (config.algo.name, config.env.id, config.model.name) == ("a2c", "CartPole-v1", "actor_critic")
    assert config.model.shared and config.model.critic
    assert (config.parallel.mode, config.parallel.workers, config.total_steps) == ("none", 1, 500_000)


def test_parallel_layout_is_a_group_for_every_algorithm():
    for algo in ("reinforce", "a2c", "nstep"):
        config = load_config(compose_config(f"algo={algo}", "parallel=sync", "parallel.workers=3"))
        assert (config.algo.name, config.parallel.mode, config.parallel.workers) == (algo, "sync", 3)
    # algo=da2c is A2C with parallel=sync; its first version's keys are aliases of parallel.*.
    da2c = load_config(compose_config("algo=da2c"))
    assert (da2c.parallel.mode, da2c.parallel.workers, da2c.env.num_envs) == ("sync", 2, 8)
    old = load_config(compose_config("algo=da2c", "algo.workers=4", "algo.mode=async"))
    assert (old.parallel.mode, old.parallel.workers, old.parallel.lr_scaling) == ("async", 4, "none")
    assert da2c.parallel.lr_scaling == "sqrt"  # sync averages the gradients of W times the samples
    assert load_config(compose_config("algo=da2c", "parallel=async")).parallel.mode == "async"


def test_command_line_overrides_win_over_algo_defaults():
    config = load_config(compose_config("algo=reinforce", "env.num_envs=4", "model=actor_critic", "model.critic=false"))
    assert config.env.num_envs == 4 and config.model.name == "actor_critic"


def test_seed_zero_is_kept():
    assert load_config(compose_config("seed=0")).seed == 0


def test_stop_return_solved_uses_env_threshold():
    assert resolve_stop_return(load_config(compose_config("stop_return=solved"))) == 475.0
    assert resolve_stop_return(load_config(compose_config("env=acrobot", "stop_return=solved"))) == -100.0
    assert resolve_stop_return(load_config(compose_config("stop_return=300"))) == 300.0


def test_configs_ship_in_the_wheel(tmp_path):
    result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                             "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    (wheel,) = tmp_path.glob("rlgrad-*.whl")
    shipped = {name for name in zipfile.ZipFile(wheel).namelist() if name.endswith(".yaml")}
    expected = {f"rlgrad/configs/{p.relative_to(CONFIG_DIR).as_posix()}" for p in CONFIG_DIR.rglob("*.yaml")}
    assert expected and expected <= shipped, sorted(expected - shipped)


def test_a_config_directory_of_your_own(tmp_path):
    # --config-dir adds a directory whose groups extend the packaged ones.
    (tmp_path / "env").mkdir()
    (tmp_path / "env" / "mycartpole.yaml").write_text("id: CartPole-v1\nname: mycartpole\nsolved: 100\n")
    result = run_cli("train", "--config-dir", str(tmp_path), "env=mycartpole", "--cfg", "job")
    assert result.returncode == 0, result.stderr
    env = yaml.safe_load(result.stdout)["env"]
    assert (env["name"], env["solved"]) == ("mycartpole", 100)


def test_the_configs_directory_at_the_top_points_into_the_package():
    top = ROOT / "configs"
    assert top.resolve() == CONFIG_DIR.resolve() and Path(CONFIG_DIR / "train.yaml").is_file()


def test_a_key_of_your_own_in_env_kwargs_and_in_wrapper_kwargs_needs_no_plus():
    assert load_config(compose_config("env=lunarlander", "env.kwargs.continuous=true")).env.kwargs == {"continuous": True}
    assert load_config(compose_config("env=gridworld", "env.kwargs.mode=random")).env.kwargs == {"mode": "random"}
    wrapped = load_config(compose_config("env=cartpole", "env.wrappers=[{ClipReward:{min_reward:-1}}]",
                                         "env.wrappers.0.ClipReward.max_reward=1"))
    assert wrapped.env.wrappers == [{"ClipReward": {"min_reward": -1, "max_reward": 1}}]
    # The documented example of env.kwargs (its schema metadata, which the configuration reference
    # shows) works as written, down to the env taking it.
    doc = next(doc for doc in key_docs(EnvConfig, "env.") if doc.key == "env.kwargs")
    config = load_config(compose_config(*shlex.split(doc.example)))
    assert config.env.kwargs == {"mode": "random"}
    observation_space, _ = env_spaces(config.env)
    assert observation_space.shape == (64,)


def test_interpolations_see_the_values_that_follow_from_the_env():
    config = load_config(compose_config("env.id=Acrobot-v1", "wandb.group=${algo.name}-${env.name}",
                                        "stop_return=${env.solved}", "wandb.tags=[${env.id}]"))
    assert (config.env.name, config.env.solved) == ("acrobot", -100.0)
    assert (config.wandb.group, config.stop_return, config.wandb.tags) == ("a2c-acrobot", -100.0, ["Acrobot-v1"])
    # module:id is recorded as env.imports and the id before interpolations see it.
    split = load_config(compose_config("env.id=gymnasium.envs.classic_control:Acrobot-v1", "wandb.group=${env.id}"))
    assert (split.env.id, split.env.imports, split.env.name) == ("Acrobot-v1", ["gymnasium.envs.classic_control"],
                                                                "acrobot")
    assert split.wandb.group == "Acrobot-v1"
    # The same through the Python API's partial mappings.
    assert load_config({"env": {"id": "Acrobot-v1"}, "wandb": {"group": "${env.name}"}}).wandb.group == "acrobot"


def test_torch_threads_zero_shares_the_machines_cores_among_the_runs_processes(monkeypatch):
    from rlgrad.build import torch_threads

    monkeypatch.setattr("os.cpu_count", lambda: 8)
    assert torch_threads(load_config(compose_config("torch_threads=0"))) == 8
    assert torch_threads(load_config(compose_config("torch_threads=0", "parallel=sync", "parallel.workers=2"))) == 4
    assert torch_threads(load_config(compose_config("torch_threads=3"))) == 3
    assert load_config(compose_config("algo=ppo", "env=minatar")).torch_threads == 0  # the CNN presets use them
