"""benchmarks/compare.py and its SB3 side without Stable-Baselines3: the SB3 side's zoo settings are
rlgrad's presets, each setup's budgets are the configs', the helpers and the refusal where SB3 is
missing. Nothing here imports SB3 or trains."""

import doctest
import importlib.util
import json
import subprocess
import sys

import pytest
import torch

from conftest import ROOT, compose_config
from rlgrad.envs.wrappers import VELOCITY_INDICES


def load_script(name: str):
    """A benchmark script as a module, its directory on the path as when it runs (benchmarks/lock.py)."""
    if str(ROOT / "benchmarks") not in sys.path:
        sys.path.append(str(ROOT / "benchmarks"))
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


compare = load_script("compare")
sb3_side = load_script("sb3_side")

# SB3's PPO defaults (stable_baselines3/ppo/ppo.py, ActorCriticPolicy's Adam eps) beside rlgrad's key
# for each: a preset that leaves a key to its default must leave SB3's.
SB3_PPO_DEFAULTS = {"learning_rate": ("lr", 3e-4), "clip_range": ("clip_range", 0.2),
                    "clip_range_vf": ("clip_range_vf", None), "target_kl": ("target_kl", None),
                    "normalize_advantage": ("normalize_advantages", True), "vf_coef": ("value_coef", 0.5),
                    "max_grad_norm": ("max_grad_norm", 0.5), "optimizer_eps": ("optimizer_eps", 1e-5)}
# The zoo's keys that rlgrad names otherwise.
RLGRAD_KEY = {"ent_coef": "entropy_coef", "learning_rate": "lr", "vf_coef": "value_coef"}


@pytest.mark.parametrize("env", ["cartpole", "lunarlander", "halfcheetah"])
def test_the_sb3_ppo_side_runs_rlgrads_ppo_presets_settings(env):
    overrides, env_id, _ = compare.SETUPS["ppo"].sps_envs[env]
    cfg = compose_config(*compare.SETUPS["ppo"].overrides, *overrides)
    zoo = sb3_side.ZOO["ppo"][env_id]
    assert cfg.env.id == env_id
    assert (cfg.env.num_envs, cfg.total_steps) == (zoo["n_envs"], zoo["n_timesteps"])
    assert zoo["normalize"] is cfg.model.normalize_obs is cfg.algo.normalize_reward
    kwargs = dict(zoo["kwargs"])
    policy = kwargs.pop("policy_kwargs", None)
    if policy is None:  # SB3's MlpPolicy: separate 64-64 tanh networks, orthogonal initialization
        policy = {"log_std_init": 0.0, "ortho_init": True, "activation_fn": "tanh", "net_arch": {"pi": [64, 64],
                                                                                                "vf": [64, 64]}}
    assert (cfg.model.log_std_init, cfg.model.init == "orthogonal", cfg.model.activation) == (
        policy["log_std_init"], policy["ortho_init"], policy["activation_fn"])
    assert not cfg.model.shared and cfg.model.critic_hidden == [] and list(cfg.model.hidden) == policy["net_arch"]["pi"]
    assert policy["net_arch"]["pi"] == policy["net_arch"]["vf"]
    for name in sb3_side.SCHEDULED:  # lin_<value>: rlgrad's value with a linear schedule
        value = kwargs.pop(name, None)
        key = RLGRAD_KEY.get(name, name)
        schedule = cfg.algo[f"{key}_schedule"]
        if value is None:
            assert (cfg.algo[key], schedule) == (SB3_PPO_DEFAULTS[name][1], "constant")
        elif isinstance(value, str):
            assert (cfg.algo[key], schedule) == (float(value.removeprefix("lin_")), "linear")
        else:
            assert (cfg.algo[key], schedule) == (value, "constant")
    for name, value in kwargs.items():
        assert cfg.algo[RLGRAD_KEY.get(name, name)] == value, name
    for name, (key, value) in SB3_PPO_DEFAULTS.items():
        if name not in zoo["kwargs"]:
            assert cfg.algo[key] == value, key
    assert cfg.algo.optimizer == "adam"


@pytest.mark.parametrize("algo", sorted(compare.SETUPS))
def test_each_setups_budgets_are_the_configs_and_the_zoos(algo):
    setup = compare.SETUPS[algo]
    assert compose_config(*setup.overrides).total_steps == setup.rlgrad_budget
    assert sb3_side.ZOO[algo][setup.solve_env]["n_timesteps"] == setup.sb3_budget
    assert {env_id for _, env_id, _ in setup.sps_envs.values()} <= set(sb3_side.ZOO[algo])


def test_the_recurrent_ppo_sides_run_the_same_settings():
    # rlgrad's env=cartpole_novel preset and sb3-contrib's RecurrentPPO side: the zoo's ppo_lstm.yml.
    setup = compare.SETUPS["ppo_lstm"]
    cfg = compose_config(*setup.overrides)
    zoo = sb3_side.ZOO["ppo_lstm"][setup.solve_env]
    kwargs = sb3_side.zoo_kwargs("ppo_lstm", setup.solve_env)
    assert (cfg.env.num_envs, cfg.total_steps) == (zoo["n_envs"], zoo["n_timesteps"])
    for name in ("n_steps", "batch_size", "gae_lambda", "gamma", "n_epochs"):
        assert cfg.algo[name] == kwargs[name], name
    assert cfg.algo.entropy_coef == kwargs["ent_coef"]
    assert (cfg.algo.lr, cfg.algo.lr_schedule) == (pytest.approx(kwargs["learning_rate"](1.0)), "linear")
    assert (cfg.algo.clip_range, cfg.algo.clip_range_schedule) == (pytest.approx(kwargs["clip_range"](1.0)), "linear")
    policy = kwargs["policy_kwargs"]
    assert (cfg.model.recurrent, cfg.model.recurrent_hidden, cfg.model.shared) == ("lstm", policy["lstm_hidden_size"],
                                                                                   not policy["enable_critic_lstm"])
    assert cfg.model.hidden == policy["net_arch"]["pi"] == policy["net_arch"]["vf"]
    assert (cfg.model.activation, cfg.model.init) == ("relu", "default") and not policy["ortho_init"]
    assert cfg.model.normalize_obs == zoo["normalize"]["norm_obs"]
    assert cfg.algo.normalize_reward == zoo["normalize"]["norm_reward"]
    assert cfg.algo.normalize_advantages == kwargs.get("normalize_advantage", True)  # SB3's default
    base, masked = sb3_side.MASKED[setup.solve_env]
    assert cfg.env.id == base and cfg.env.wrappers == ["MaskVelocity"]
    assert VELOCITY_INDICES[base] == masked


def test_the_zoo_schedules_run_from_the_value_down_to_zero():
    kwargs = sb3_side.zoo_kwargs("ppo", "CartPole-v1")
    assert kwargs["learning_rate"](1.0) == pytest.approx(1e-3) and kwargs["learning_rate"](0.0) == 0.0
    assert kwargs["clip_range"](0.5) == pytest.approx(0.1)
    assert sb3_side.zoo_kwargs("ppo", "LunarLander-v3")["n_steps"] == 1024  # the rest as the table has it


def test_the_sb3_interpreter_is_bench_venvs_where_it_exists(tmp_path):
    assert compare.default_sb3_python(tmp_path / "missing") == sys.executable
    python = tmp_path / "python"
    python.touch()
    assert compare.default_sb3_python(python) == str(python)


@pytest.mark.parametrize("module", [compare, sb3_side], ids=["compare", "sb3_side"])
def test_doctests(module):
    assert doctest.testmod(module).failed == 0


@pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is not None, reason="SB3 is installed here")
def test_the_sb3_side_says_how_to_get_sb3_where_it_is_missing(tmp_path):
    result = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "sb3_side.py"), "versions", "--algo", "ppo",
                             "--out", str(tmp_path / "v.json")], capture_output=True, text=True, timeout=60)
    assert result.returncode != 0 and "make bench-venv" in result.stderr
    assert not (tmp_path / "v.json").exists()


@pytest.mark.parametrize("table", ["a2c", "ppo", "ppo_lstm"])
def test_every_zoo_row_runs_its_preset_at_the_zoos_budget(table):
    # What benchmarks/zoo.py trains for each row: the preset (plus the row's overrides) composes and
    # its budget is the zoo's; the ppo_lstm control is the same run without the recurrent layer.
    zoo = load_script("zoo")
    for name, row in zoo.TABLES[table].items():
        cfg = compose_config(f"algo={zoo.TRAINS.get(table, table)}", f"env={row.get('preset', name)}",
                             *row.get("overrides", []))
        assert cfg.total_steps == row["budget"], name
        assert cfg.env.id == row["id"].split(",")[0], name
    if table == "ppo_lstm":
        control = zoo.TABLES[table]["cartpole_novel_mlp"]
        recurrent = compose_config("algo=ppo", "env=cartpole_novel")
        plain = compose_config("algo=ppo", "env=cartpole_novel", *control["overrides"])
        assert recurrent.model.recurrent != "none" and plain.model.recurrent == "none"
        assert plain.algo == recurrent.algo and plain.env == recurrent.env


def test_add_seeds_keeps_the_saved_runs_of_the_env_on_other_seeds_only(tmp_path):
    zoo = load_script("zoo")
    saved = tmp_path / "zoo_ppo.json"
    runs = [{"env": "lunarlander", "seed": s, "final": 200.0 + s} for s in range(5)]
    runs.append({"env": "cartpole", "seed": 7, "final": 500.0})
    saved.write_text(json.dumps({"rows": [], "runs": runs}))
    kept = zoo.saved_runs_on_other_seeds(saved, "lunarlander", [3, 4, 5])
    assert [r["seed"] for r in kept] == [0, 1, 2]  # seeds 3 and 4 are rerun; cartpole's run is not this env's
    assert zoo.saved_runs_on_other_seeds(tmp_path / "missing.json", "lunarlander", [0]) == []


def test_the_minatar_sb3_side_runs_the_ppo_presets_settings_and_network():
    pixels = load_script("pixels")
    cfg = compose_config("algo=ppo", "env=minatar")
    sb3 = pixels.SB3_PPO
    algo = cfg.algo

    def sb3_schedule(value: float, schedule: str) -> float | str:
        return {"constant": value, "linear": f"lin_{value}"}[schedule]

    assert sb3 == {"n_envs": cfg.env.num_envs, "n_steps": algo.n_steps, "batch_size": algo.batch_size,
                   "n_epochs": algo.n_epochs, "learning_rate": sb3_schedule(algo.lr, algo.lr_schedule),
                   "clip_range": sb3_schedule(algo.clip_range, algo.clip_range_schedule),
                   "ent_coef": algo.entropy_coef, "vf_coef": algo.value_coef, "gamma": algo.gamma,
                   "gae_lambda": algo.gae_lambda, "max_grad_norm": algo.max_grad_norm,
                   "channels": cfg.model.encoder_kwargs.channels[0], "features": cfg.model.encoder_kwargs.features}
    # The rest of the network: one 3x3/1 convolution, heads straight on the shared features.
    assert (list(cfg.model.encoder_kwargs.get("kernels", [3])), list(cfg.model.encoder_kwargs.get("strides", [1]))) \
        == ([3], [1])
    assert cfg.model.shared and list(cfg.model.hidden) == [] and list(cfg.model.critic_hidden) == []
    assert algo.normalize_advantages and not algo.normalize_reward and not cfg.model.normalize_obs
    assert algo.clip_range_vf is None and algo.target_kl is None and algo.optimizer_eps == 1e-5



@pytest.mark.parametrize("shape", list(load_script("step_cost").SHAPES))
def test_the_step_cost_benchmark_times_the_same_step_both_ways(shape):
    # Its two steppers take the same step from the same policy: what it times is one step, two ways.
    step_cost = load_script("step_cost")
    grads = []
    for by_hand in (False, True):
        step, optimizer = step_cost.stepper(*step_cost.SHAPES[shape], by_hand=by_hand)
        step()
        grads.append(optimizer.grad.clone())  # the clipped gradient the step took
    assert grads[0].abs().max() > 0
    torch.testing.assert_close(grads[1], grads[0], rtol=1e-5, atol=1e-7)
