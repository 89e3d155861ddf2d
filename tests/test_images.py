"""Image observations: the CNN encoders, uint8 frames end to end, the learning-only Atari signals
(reward signs, life loss), MinAtar and ALE through the CLI, exact resume and export on raw frames."""

import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

from conftest import SMOKE, compose_config, learning_rows, run_cli, run_main, summary_of
from rlgrad import checkpoint
from rlgrad.build import build_agent, build_policy
from rlgrad.config.validate import load_config
from rlgrad.encoders import ConvEncoder, choose_encoder, cnn_settings, image_layout
from rlgrad.errors import ConfigError
from rlgrad.rollout import Collector, life_lost
from rlgrad.run import train

pytest.importorskip("minatar")
MINATAR = ("algo=ppo", "env=minatar", "env.num_envs=2", "algo.n_steps=32", "algo.batch_size=32", "algo.n_epochs=2")


def frames(high: int, shape, dtype=np.uint8) -> gym.spaces.Box:
    return gym.spaces.Box(0, high, shape, dtype)


# ---- the encoders --------------------------------------------------------------------------------
def test_the_encoder_follows_the_observation_shape_and_refuses_what_does_not_fit():
    assert choose_encoder(gym.spaces.Box(-1, 1, (4,)), "auto") == "mlp"
    assert choose_encoder(frames(255, (4, 84, 84)), "auto") == "cnn"
    assert choose_encoder(frames(1, (10, 10, 4), np.bool_), "auto") == "cnn"
    with pytest.raises(ConfigError, match="model.encoder=mlp cannot read the image.*FlattenObservation"):
        choose_encoder(frames(255, (84, 84)), "mlp")
    with pytest.raises(ConfigError, match="model.encoder=cnn needs image observations"):
        choose_encoder(gym.spaces.Box(-1, 1, (4,)), "cnn")
    # FrameStackObservation over a vector: a 2-D float Box is a stack of vectors, not an image
    with pytest.raises(ConfigError, match="stack of vectors.*FlattenObservation"):
        choose_encoder(gym.spaces.Box(-1, 1, (4, 6)), "auto")
    # Atari's frames get the Nature CNN, MinAtar's the small one
    assert cnn_settings((4, 84, 84), {})["channels"] == [32, 64, 64]
    assert cnn_settings((10, 10, 4), {})["channels"] == [16]
    with pytest.raises(ConfigError, match="do not fit frames of 10x10"):
        cnn_settings((10, 10, 4), {"kernels": [11], "strides": [1], "channels": [8]})
    with pytest.raises(ConfigError, match="unknown model.encoder_kwargs key 'kernel'"):
        cnn_settings((10, 10, 4), {"kernel": [3]})


def test_channels_last_and_first_frames_give_the_same_features_and_bytes_are_scaled_inside():
    torch.manual_seed(0)
    hwc = ConvEncoder(frames(255, (10, 10, 3)), cnn_settings((10, 10, 3), {}))
    chw = ConvEncoder(frames(255, (3, 10, 10)), cnn_settings((3, 10, 10), {}))
    chw.load_state_dict(hwc.state_dict())
    assert (image_layout((10, 10, 3)), image_layout((3, 10, 10))) == ("hwc", "chw")
    pixels = torch.randint(0, 256, (5, 10, 10, 3), dtype=torch.uint8)
    torch.testing.assert_close(hwc(pixels), chw(pixels.permute(0, 3, 1, 2)))
    # uint8 in [0, 255] is the float frame in [0, 1]; leading batch dimensions are kept
    as_float = ConvEncoder(gym.spaces.Box(0.0, 1.0, (10, 10, 3)), cnn_settings((10, 10, 3), {}))
    as_float.load_state_dict(hwc.state_dict())
    torch.testing.assert_close(hwc(pixels), as_float(pixels.float() / 255))
    assert hwc(pixels.view(5, 1, 10, 10, 3)).shape == (5, 1, 128)


def test_a_bfloat16_encoder_keeps_float32_weights_and_gradients_and_rounds_like_bfloat16():
    space, actions = frames(1, (10, 10, 4), np.bool_), gym.spaces.Discrete(3)
    torch.manual_seed(0)
    wide = load_config(compose_config("algo=ppo", "env=minatar")).model  # the preset: 32 channels, 256 features
    assert wide.precision == "bfloat16"
    low = build_policy(wide, space, actions)
    full = build_policy(load_config(compose_config("algo=ppo", "env=minatar", "model.precision=float32")).model,
                        space, actions)
    full.load_state_dict(low.state_dict())  # the same weights; only the encoder's arithmetic differs
    assert all(p.dtype == torch.float32 for p in low.parameters())
    obs = torch.rand(64, 10, 10, 4) > 0.8
    (low_dist, low_value), (full_dist, full_value) = low(obs), full(obs)
    assert low_value.dtype == torch.float32 and low_dist.logits.dtype == torch.float32
    # bfloat16 keeps 8 bits of mantissa: within a few of its units, and not float32's result
    features, reference = low._observe(obs), full._observe(obs)
    assert not torch.equal(features, reference)
    torch.testing.assert_close(features, reference, rtol=0.03, atol=0.03 * float(reference.detach().abs().max()))
    grads = []
    for policy, (dist, value) in ((low, (low_dist, low_value)), (full, (full_dist, full_value))):
        policy.zero_grad()
        (dist.log_prob(torch.zeros(64, dtype=torch.long)).mean() + value.square().mean()).backward()
        grads.append(torch.cat([p.grad.flatten() for p in policy.parameters() if p.grad is not None]))
    assert grads[0].dtype == torch.float32
    assert float(torch.nn.functional.cosine_similarity(grads[0], grads[1], dim=0)) > 0.99


def test_a_cnn_ppo_rollout_records_the_acting_policys_log_probs_and_values():
    # PPO with a CNN keeps the acting passes' log-probs and values instead of a second pass over the
    # rollout: the same numbers that pass gives, and the same actions from the same random state.
    config = load_config(compose_config(*MINATAR, "model.precision=float32", "seed=4"))
    agent = build_agent(config)
    try:
        assert agent.algorithm.record_terms
        collector, policy = agent.collector, agent.policy
        recorded = collector.collect(16, record_terms=True)
        with torch.inference_mode():  # the recording path's draw is act's: the same actions
            torch.manual_seed(7)
            acted = policy.act(collector.obs)
            torch.manual_seed(7)
            assert torch.equal(policy(collector.obs)[0].sample(), acted)
        assert recorded.log_probs is not None and recorded.values is not None
        assert recorded.log_probs.shape == (16, 2) and recorded.values.shape == (17, 2)
        with torch.no_grad():
            dist, values = policy.evaluate_rollout(recorded.obs.flatten(0, 1), 16 * 2)
        torch.testing.assert_close(recorded.log_probs.flatten(), dist.log_prob(recorded.actions.flatten()))
        torch.testing.assert_close(recorded.values.flatten(), values)
        plain = collector.collect(4)
        assert plain.log_probs is None and plain.values is None  # A2C's: its update's own pass has the graph
    finally:
        agent.close()


# ---- the learning-only signals -------------------------------------------------------------------
class LivesEnv(gym.Env):
    """Frames of bytes; reward 7 every step; a life lost every 3 steps, the game over with the last."""

    observation_space = gym.spaces.Box(0, 255, (6, 6, 1), np.uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.lives = 0, 2
        return np.full((6, 6, 1), 200, np.uint8), {"lives": self.lives}

    def step(self, action):
        self.t += 1
        if self.t % 3 == 0:
            self.lives -= 1
        return np.full((6, 6, 1), self.t, np.uint8), 7.0, self.lives == 0, False, {"lives": self.lives}


def test_life_lost_is_a_drop_in_lives_that_does_not_end_the_game():
    assert life_lost(None, np.array([3]), np.array([False])).tolist() == [False]
    assert life_lost(np.array([2, 2]), np.array([1, 0]), np.array([False, True])).tolist() == [True, False]


def test_reward_signs_and_life_loss_reach_learning_only_and_frames_stay_bytes():
    gym.register("tests/Lives-v0", entry_point=LivesEnv)
    envs = gym.make_vec("tests/Lives-v0", num_envs=1, vectorization_mode="sync")
    cfg = load_config(compose_config(*SMOKE, "env.id=tests/Lives-v0", "env.vectorization=sync", "model.hidden=[]",
                                     "model.encoder_kwargs={channels:[2],kernels:[3],strides:[1],features:8}"))
    policy = build_policy(cfg.model, envs.single_observation_space, envs.single_action_space, cfg.algo)
    collector = Collector(envs, policy, seed=0, device=torch.device("cpu"), clip_reward=True,
                          terminal_on_life_loss=True)
    batch = collector.collect(8)  # steps 1..6 are the game (lives lost at 3 and 6), row 6 the autoreset one
    assert batch.obs.dtype == torch.uint8 and batch.obs.shape == (9, 1, 6, 6, 1)
    assert batch.obs[1:4, 0, 0, 0, 0].tolist() == [1, 2, 3]  # the raw bytes, not a float copy
    assert batch.rewards[:, 0].tolist() == [1, 1, 1, 1, 1, 1, 0, 1]  # the signs of 7 (0 on the autoreset row)
    assert batch.terminated[:, 0].tolist() == [False, False, True, False, False, True, False, False]
    assert batch.valid[:, 0].tolist() == [True] * 6 + [False, True]  # a lost life is no reset: its next row is real
    assert batch.episodes.returns == [42.0] and batch.episodes.lengths == [6]  # the game: 6 x 7, raw
    plain = Collector(gym.make_vec("tests/Lives-v0", num_envs=1, vectorization_mode="sync"), policy, seed=0,
                      device=torch.device("cpu"))
    other = plain.collect(8)
    assert other.rewards[:6, 0].tolist() == [7.0] * 6 and other.terminated[:, 0].tolist()[:5] == [False] * 5


# ---- MinAtar and ALE through the CLI -------------------------------------------------------------
def test_a_minatar_ppo_run_keeps_bytes_resumes_exactly_and_exports_raw_frames(tmp_path, capsys):
    overrides = (*SMOKE, *MINATAR, "total_steps=384", "checkpoint.every_steps=128", "checkpoint.keep=5",
                 "eval.every_steps=192", "eval.episodes=2", "seed=3")
    config = load_config(compose_config(*overrides))
    agent = build_agent(config)
    assert agent.collector.collect(4).obs.dtype == torch.uint8 and agent.policy.encoder is not None
    agent.close()
    full = tmp_path / "full"
    train(compose_config(*overrides), full)
    periodic = sorted((full / "checkpoints").glob("step_*.pt"), key=lambda p: int(p.stem[5:]))
    collector = checkpoint.load(periodic[0])["collector"]
    assert collector["obs"].dtype == torch.uint8 and (collector["episode_length"] > 0).any()  # mid-game
    stopped = tmp_path / "stopped"
    shutil.copytree(full, stopped)
    shutil.copy(periodic[0], stopped / "checkpoints" / "last.pt")
    result = run_main(capsys, "train", f"resume={stopped}")
    assert result.returncode == 0, result.stderr
    assert "was not restored" not in result.stdout + result.stderr  # MinAtar's games are saved with the run
    assert learning_rows(stopped / "metrics.csv") == learning_rows(full / "metrics.csv")
    assert learning_rows(stopped / "eval.csv") == learning_rows(full / "eval.csv")
    assert summary_of(stopped)["env_steps"] == summary_of(full)["env_steps"]
    # whole episodes through the checkpoint's policy and through each export: the same actions
    from rlgrad.artifacts import load_trained_policy
    from rlgrad.commands.export import export_run, load_exported

    trained = load_trained_policy(full, "last")
    assert trained.policy.encoder_dtype == torch.bfloat16  # the preset trains the CNN in bfloat16
    trained.policy.use_float32()  # exports compute in float32: the checkpoint's weights in float32
    env = gym.make("MinAtar/Breakout-v1")
    for fmt in ("torchscript", "onnx"):
        run = load_exported(export_run(full, format=fmt, checkpoint="last"), fmt)
        obs, _ = env.reset(seed=11)
        for _ in range(200):
            frame = torch.as_tensor(obs, dtype=torch.uint8).unsqueeze(0)  # the env's raw frame
            with torch.inference_mode():
                expected = int(trained.policy.act(frame, deterministic=True)[0])
            assert int(run(frame)[0][0]) == expected, fmt
            obs, _, terminated, truncated, _ = env.step(expected)
            if terminated or truncated:
                obs, _ = env.reset()


@pytest.mark.parametrize("args", [
    ("env=minatar", "model.encoder=mlp"),
    ("env=cartpole", "model.encoder=cnn"),
    ("env=cartpole", "env.wrappers=[{FrameStackObservation:{stack_size:4}}]"),
    ("env=cartpole", "env.atari.preprocess=true"),
    ("env=minatar", "model.normalize_obs=true"),
    ("env=minatar", "model.encoder_kwargs={kernels:[11],strides:[1],channels:[4]}"),
    ("env=atari", "env.atari.frame_stack=0"),
    ("env=cartpole", "model.precision=bfloat16"),
    ("env=minatar", "model.encoder=mlp", "env.wrappers=[FlattenObservation]", "model.precision=bfloat16"),
    ("env=minatar", "model.precision=float16"),
], ids=["image-mlp", "vector-cnn", "vector-stack", "atari-on-cartpole", "image-normalize", "kernel-too-big",
        "no-frames", "bfloat16-without-cnn", "bfloat16-with-mlp", "unknown-precision"])
def test_bad_image_inputs_end_in_one_line_and_write_nothing(tmp_path, args, capsys):
    run_dir = tmp_path / "run"
    result = run_main(capsys, "train", *args, "total_steps=64", f"hydra.run.dir={run_dir}")
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rlgrad: error:"), result.stderr
    assert not run_dir.exists()


def test_smoke_runs_train_on_an_ale_game_and_a_minatar_game(tmp_path):
    pytest.importorskip("ale_py")
    for name, args in (("ale", ("algo=ppo", "env=atari", "env.id=ALE/Pong-v5", "env.num_envs=2",
                                "env.vectorization=sync", "algo.n_steps=64", "algo.batch_size=64",
                                "algo.n_epochs=1", "env.max_episode_steps=100")),
                       ("minatar", ("algo=a2c", "env=minatar", "env.id=MinAtar/SpaceInvaders-v1",
                                    "env.num_envs=4"))):
        run_dir = tmp_path / name
        result = run_cli("train", *args, "total_steps=256", "eval.episodes=1", "progress=none",
                         f"hydra.run.dir={run_dir}", cwd=tmp_path, timeout=300)
        assert result.returncode == 0, result.stderr
        assert summary_of(run_dir)["env_steps"] >= 256
        assert checkpoint.load(run_dir / "checkpoints" / "last.pt")["collector"]["obs"].dtype == torch.uint8


def test_frames_train_with_a_recurrent_layer_and_in_a_sync_pair(tmp_path):
    # A GRU between the CNN and the heads: the export takes (raw frames, state), checked on sequences.
    recurrent = tmp_path / "gru"
    train(compose_config(*SMOKE, *MINATAR, "model.recurrent=gru", "model.recurrent_hidden=16", "total_steps=256",
                         "eval.episodes=1"), recurrent)
    from rlgrad.commands.export import export_run

    assert export_run(recurrent, format="torchscript", checkpoint="last").is_file()
    # Two sync workers gather their collectors' byte frames and MinAtar games into one checkpoint.
    pair = tmp_path / "sync"
    train(compose_config(*SMOKE, *MINATAR, "parallel=sync", "parallel.workers=2", "total_steps=256",
                         "eval.episodes=1"), pair)
    payload = checkpoint.load(pair / "checkpoints" / "last.pt")
    assert summary_of(pair)["env_steps"] >= 256
    assert payload["collector"]["obs"].dtype == torch.uint8 and payload["env_state"] is not None
