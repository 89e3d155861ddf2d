"""``rlgrad eval`` and ``rlgrad export`` on a smoke run: determinism, the results file, the video,
one-line errors for bad checkpoints, and exported policies that match the checkpoint."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import compose_config, run_main
from rlgrad import checkpoint
from rlgrad.artifacts import load_trained_policy
from rlgrad.commands.eval import eval_command
from rlgrad.commands.export import export_run, random_observations
from rlgrad.errors import CheckpointError, UserError
from rlgrad.run import train

# torch 2.10+ marks TorchScript deprecated; loading it is what a user of format=torchscript does.
pytestmark = pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory) -> Path:
    """A CartPole smoke run (in-process: train() writes .hydra/config.yaml as the CLI does)."""
    directory = tmp_path_factory.mktemp("eval") / "run"
    summary = train(compose_config("experiment=smoke", "progress=none"), directory)
    assert summary["status"] == "completed" and (directory / ".hydra" / "config.yaml").is_file()
    return directory


def test_deterministic_eval_twice_gives_the_same_result(run_dir, capsys):
    first = eval_command([str(run_dir), "episodes=4", "deterministic=true", "seed=3"], debug=False)
    second = eval_command([str(run_dir), "episodes=4", "deterministic=true", "seed=3"], debug=False)
    out = capsys.readouterr().out
    assert first["returns"] == second["returns"] and first["lengths"] == second["lengths"]
    assert len(first["returns"]) == 4 and first["return_mean"] == pytest.approx(np.mean(first["returns"]))
    assert first["checkpoint"].endswith("best.pt") and first["env"] == "CartPole-v1"
    assert f"return: {first['return_mean']:.2f} ± {first['return_std']:.2f}" in out and "length: " in out
    files = sorted(run_dir.glob("eval_*.json"))
    assert len(files) >= 2
    saved = json.loads(files[-1].read_text())
    assert saved["returns"] == second["returns"] and saved["deterministic"] is True and saved["seed"] == 3


def test_eval_cli_records_a_video_with_the_return_in_its_name(run_dir, capsys):
    result = run_main(capsys, "eval", str(run_dir), "episodes=2", "checkpoint=last", "video=true")
    assert result.returncode == 0, result.stderr[-2000:]
    videos = list((run_dir / "videos").glob("last_*_return_*"))
    assert len(videos) == 1 and videos[0].suffix in (".mp4", ".gif")
    assert f"video: {videos[0]}" in result.stdout
    import imageio.v2 as imageio

    with imageio.get_reader(videos[0]) as reader:
        frames = [frame for frame in reader]  # not list(reader): its len() is inf for ffmpeg streams
    episode_return = float(videos[0].stem.rsplit("_return_", 1)[1])
    assert len(frames) == int(episode_return) + 1  # CartPole: +1 per step, plus the reset frame
    assert frames[0].ndim == 3 and frames[0].shape[2] == 3 and frames[0].std() > 0


def test_video_falls_back_to_gif_without_an_mp4_encoder(run_dir, monkeypatch, capsys):
    import rlgrad.commands.eval

    monkeypatch.setattr(rlgrad.commands.eval, "_have_ffmpeg", lambda: False)
    record = eval_command([str(run_dir), "episodes=1", "video=true"], debug=False)
    video = Path(record["video"])
    assert video.suffix == ".gif" and video.parent == run_dir / "videos" and "_return_" in video.name
    assert video.read_bytes()[:6] == b"GIF89a"
    assert not list(video.parent.glob(".recording_*"))  # the partial file was renamed, not left behind


def test_bad_checkpoints_are_one_line_errors(run_dir, tmp_path, capsys):
    with pytest.raises(UserError, match="does not exist"):
        eval_command([str(tmp_path / "missing")], debug=False)
    with pytest.raises(CheckpointError, match=r"checkpoint=best\|last\|PATH \(available: best.pt, last.pt"):
        eval_command([str(run_dir), "checkpoint=step_1.pt"], debug=False)

    # A checkpoint trained on another env (its config and spaces say Acrobot).
    payload = checkpoint.load(run_dir / "checkpoints" / "best.pt")
    payload["config"]["env"].update(id="Acrobot-v1", name="acrobot")
    payload["spaces"] = {"observation": "Box(-28.274334, 28.274334, (6,), float32)", "action": "Discrete(3)"}
    checkpoint.save(tmp_path / "acrobot.pt", {k: v for k, v in payload.items() if k not in ("format", "rlgrad_version")})
    with pytest.raises(CheckpointError, match="trained on env 'Acrobot-v1', but the run is for 'CartPole-v1'"):
        eval_command([str(run_dir), f"checkpoint={tmp_path / 'acrobot.pt'}"], debug=False)

    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes((run_dir / "checkpoints" / "best.pt").read_bytes()[:500])
    result = run_main(capsys, "eval", str(run_dir), f"checkpoint={corrupt}")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("rlgrad: error: checkpoint")
    assert "corrupt or truncated" in result.stderr
    for args in (["episodes=0"], ["device=tpu"]):
        with pytest.raises(UserError):
            eval_command([str(run_dir), *args], debug=False)


def _reference(run_dir: Path, obs: torch.Tensor):
    """The checkpoint's own policy: argmax action and probabilities."""
    trained = load_trained_policy(run_dir, "best")
    with torch.inference_mode():
        dist, _ = trained.policy(obs)
        return dist.mode().numpy(), dist.probs.numpy()


def test_torchscript_export_matches_the_checkpoint(run_dir, tmp_path, capsys):
    path = export_run(run_dir, format="torchscript", out=tmp_path / "policy.pt")
    assert "checked on 64 random observations" in capsys.readouterr().out
    extra = {"rlgrad.json": ""}
    loaded = torch.jit.load(str(path), _extra_files=extra)  # plain torch, no rlgrad classes
    assert json.loads(extra["rlgrad.json"])["outputs"] == ["action", "probs"]
    obs = random_observations(load_trained_policy(run_dir).observation_space, 100, seed=7)
    action, probs = loaded(obs)
    want_action, want_probs = _reference(run_dir, obs)
    assert action.dtype == torch.int64 and np.array_equal(action.numpy(), want_action)
    assert action.grad_fn is None and probs.grad_fn is None  # an inference module: no autograd graph
    np.testing.assert_allclose(probs.numpy(), want_probs, atol=1e-6)
    assert loaded(obs[:1])[1].shape == (1, 2)  # any batch size
    one_action, one_probs = loaded(obs[0])  # and one observation, unbatched
    assert one_action.item() == want_action[0] and one_probs.shape == (2,)


def test_onnx_export_matches_the_checkpoint(run_dir, tmp_path):
    import onnxruntime as ort

    path = export_run(run_dir, format="onnx")
    assert path == run_dir / "export" / "policy_best.onnx" and path.is_file()
    assert not list(path.parent.glob("*.data"))  # one self-contained file
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["obs"]
    assert [o.name for o in session.get_outputs()] == ["action", "probs"]
    obs = random_observations(load_trained_policy(run_dir).observation_space, 33, seed=11)
    action, probs = session.run(None, {"obs": obs.numpy()})
    want_action, want_probs = _reference(run_dir, obs)
    assert np.array_equal(action, want_action)
    np.testing.assert_allclose(probs, want_probs, atol=1e-5)


@pytest.mark.parametrize("extra", [("model.sde=false",), ("model.sde=true",)], ids=["gaussian", "sde"])
def test_continuous_policy_exports_its_clipped_mean(tmp_path, extra):
    run = tmp_path / "pendulum"
    train(compose_config("env=pendulum", "experiment=smoke", "progress=none", "total_steps=300", *extra), run)
    path = export_run(run, format="torchscript", checkpoint="last")
    trained = load_trained_policy(run, "last")
    obs = random_observations(trained.observation_space, 50, seed=3)
    with torch.inference_mode():
        (action,) = torch.jit.load(str(path))(obs)
        dist, _ = trained.policy(obs)
    space = trained.action_space
    np.testing.assert_allclose(action.numpy(), np.clip(dist.mean.numpy(), space.low, space.high), atol=1e-6)
    assert action.shape == (50, 1) and action.grad_fn is None
    (single,) = torch.jit.load(str(path))(obs[0])  # one unbatched observation
    assert single.shape == (1,) and single.grad_fn is None
    torch.testing.assert_close(single, action[0])


def test_export_refuses_an_unknown_format(run_dir):
    with pytest.raises(UserError, match="format='tflite' is not supported: choose one of torchscript, onnx"):
        export_run(run_dir, format="tflite")


CORRIDOR = '''"""A corridor: action 1 steps right, 0 stays; the far end pays 1 and ends the episode."""
import gymnasium as gym
import numpy as np


class Corridor(gym.Env):
    observation_space = gym.spaces.Box(0.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.position = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.position = min(self.position + int(action), 4)
        done = self.position == 4
        return np.array([self.position / 4], np.float32), float(done), done, False, {}


gym.register(id="myenvs/Corridor-v0", entry_point=Corridor, max_episode_steps=20)
'''


def test_an_env_package_of_your_own_trains_evaluates_resumes_and_exports(tmp_path):
    """``env.imports=[myenvs]`` and ``env.id=myenvs:...`` train; a fresh shell evaluates and resumes
    the run (the config re-imports the package); exporting needs neither the package nor the env."""
    import os
    import subprocess
    import sys

    import yaml

    from conftest import ROOT, cli_env, run_cli

    packages = tmp_path / "packages"
    (packages / "myenvs").mkdir(parents=True)
    (packages / "myenvs" / "__init__.py").write_text(CORRIDOR)
    with_package = {"PYTHONPATH": os.pathsep.join([str(packages), str(ROOT), os.environ.get("PYTHONPATH", "")])}
    tiny = ("experiment=smoke", "progress=none", "total_steps=300", "eval.every_steps=0", "eval.episodes=2")

    imported, named = tmp_path / "imported", tmp_path / "named"
    for run_dir, how in ((imported, ["env.imports=[myenvs]", "env.id=myenvs/Corridor-v0"]),
                         (named, ["env.id=myenvs:myenvs/Corridor-v0"])):
        result = run_cli("train", *tiny, *how, f"hydra.run.dir={run_dir}", env=with_package)
        assert result.returncode == 0, result.stderr
        env = yaml.safe_load((run_dir / ".hydra" / "config.yaml").read_text())["env"]
        assert (env["id"], env["imports"], env["name"]) == ("myenvs/Corridor-v0", ["myenvs"], "corridor")

    evaluated = run_cli("eval", str(imported), "episodes=2", env=with_package)
    assert evaluated.returncode == 0 and "myenvs/Corridor-v0, 2 episodes" in evaluated.stdout, evaluated.stderr
    resumed = run_cli("train", f"resume={named}", "total_steps=600", "resume_new_episodes=true", env=with_package)
    assert resumed.returncode == 0 and f"resuming {named} from step" in resumed.stdout, resumed.stderr
    assert summary_of_run(named)["env_steps"] >= 600

    # This process has never imported myenvs, nor can it: export needs no env; eval says what is missing.
    assert "myenvs" not in sys.modules
    path = export_run(named, format="torchscript", out=tmp_path / "corridor.pt")
    action, probs = torch.jit.load(str(path))(torch.tensor([[0.25]]))
    assert action.shape == (1,) and probs.shape == (1, 2)
    with pytest.raises(CheckpointError, match="env.imports: no module named 'myenvs': install the package"):
        eval_command([str(named)], debug=False)

    # A run trained from Python after `import myenvs` records no env.imports: it still exports, and
    # evaluating it names the fix (not "this rlgrad version").
    python_run = tmp_path / "python"
    script = ("import myenvs\nfrom rlgrad.config import compose_config\nfrom rlgrad.run import train\n"
              f"train(compose_config({', '.join(map(repr, tiny))}, 'env.id=myenvs/Corridor-v0'), {str(python_run)!r})\n")
    done = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=cli_env(with_package), capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert export_run(python_run, checkpoint="last").is_file()
    with pytest.raises(CheckpointError) as refused:
        eval_command([str(python_run)], debug=False)
    assert "version" not in str(refused.value) and "env.imports=[<package>]" in str(refused.value)


def summary_of_run(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def test_export_builds_no_env(run_dir, tmp_path, monkeypatch):
    import rlgrad.artifacts

    def no_env(*args, **kwargs):
        raise AssertionError("export built the env")

    monkeypatch.setattr(rlgrad.artifacts, "env_spaces", no_env)
    assert export_run(run_dir, format="torchscript", out=tmp_path / "policy.pt").is_file()
