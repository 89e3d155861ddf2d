"""Recurrent policies (model.recurrent): the cells are torch's, the state is the initial one at
every episode's first step (rollouts, evaluation, autoreset rows included), the update replays what
acting saw, sequences of one step are the feed-forward update, exports play whole episodes as the
checkpoint does, and MaskVelocity hides the velocities."""

import gymnasium as gym
import numpy as np
import pytest
import torch

from conftest import SMOKE, CountingEnv, compose_config
from rlgrad.algos import make_algorithm
from rlgrad.algos.ppo import local_pieces
from rlgrad.build import Agent, build_optimizer, build_policy, seed_everything
from rlgrad.config.schema import EnvConfig, ModelConfig
from rlgrad.config.validate import load_config
from rlgrad.envs import make_vec_env
from rlgrad.envs.actions import EnvActions
from rlgrad.evaluation import EpisodeMemory, Evaluator
from rlgrad.learner import Learner
from rlgrad.policies import PolicyNetwork, run_mlp
from rlgrad.recurrent import RecurrentCell, gru_cell, lstm_cell, reset_where
from rlgrad.rollout import Collector, EpisodeStats, Rollout

KINDS = ("lstm", "gru")


# ---- the cells --------------------------------------------------------------------------------------
@pytest.mark.parametrize("kind", KINDS)
def test_the_cells_are_torchs_and_a_replay_is_the_steps_with_their_resets(kind):
    torch.manual_seed(0)
    cell = RecurrentCell(kind, 3, 5)
    torch_cell = torch.nn.LSTMCell(3, 5) if kind == "lstm" else torch.nn.GRUCell(3, 5)
    for name, weight in zip(("weight_ih", "weight_hh", "bias_ih", "bias_hh"), cell.weights(), strict=True):
        setattr(torch_cell, name, weight)
    x, state = torch.randn(4, 3), torch.randn(4, cell.state_size)
    new = cell.step(x, state)
    if kind == "lstm":
        h, c = torch_cell(x, (state[:, :5], state[:, 5:]))
        torch.testing.assert_close(new, torch.cat([h, c], dim=-1))
    else:
        torch.testing.assert_close(new, torch_cell(x, state))
    # A replay of 9 steps with episode starts scattered over it: what stepping with the resets gives.
    xs, starts = torch.randn(9, 4, 3), torch.rand(9, 4) < 0.3
    starts[:, 0] = False  # one column never resets: its state comes from the given one throughout
    out = cell.replay(xs, starts, state)
    s, outs = state, []
    for t in range(9):
        s = cell.step(xs[t], reset_where(s, starts[t]))
        outs.append(cell.output(s))
    torch.testing.assert_close(out, torch.stack(outs), atol=1e-6, rtol=0)
    assert lstm_cell is not gru_cell


# ---- the state at episode starts ---------------------------------------------------------------------
class VaryingEnv(CountingEnv):
    """CountingEnv whose episodes last 2, 3 or 4 steps, by the seed of its first reset: in a batched
    evaluation the envs that finish first step on through autoreset rows into new episodes."""

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self.length = 2 + seed % 3
        return super().reset(seed=seed, options=options)


if "tests/Counting-v0" not in gym.registry:
    gym.register("tests/Counting-v0", entry_point=VaryingEnv)


def counting_policy(kind: str, critic_memory: bool = True) -> PolicyNetwork:
    torch.manual_seed(1)
    return PolicyNetwork(CountingEnv.observation_space, CountingEnv.action_space,
                         ModelConfig(hidden=[4], recurrent=kind, recurrent_hidden=3, shared=not critic_memory))


def record_steps(policy: PolicyNetwork) -> list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]:
    """Every (observation, state, new state) of the actor's recurrent layer's steps, as acting calls it."""
    seen, step = [], policy.memory.step

    def recording(x, state):
        new = step(x, state)
        seen.append((x[:, 0].clone(), state.clone(), new.clone()))
        return new

    policy.memory.step = recording
    return seen


def assert_initial_exactly_at_episode_starts(seen) -> int:
    starts = 0
    for obs, state, _ in seen:
        first = torch.remainder(obs, 10) == 0  # the observations that begin an episode
        zero = (state == 0).all(dim=1)
        assert torch.equal(first, zero), (obs, state)
        starts += int(first.sum())
    return starts


@pytest.mark.parametrize("kind", KINDS)
def test_the_state_is_initial_at_every_episodes_first_step_of_a_rollout(kind):
    envs = gym.vector.SyncVectorEnv([CountingEnv, lambda: gym.wrappers.TimeLimit(CountingEnv(length=9), 2)])
    policy = counting_policy(kind)
    seen = record_steps(policy)
    collector = Collector(envs, policy, seed=0, device=torch.device("cpu"))
    rollouts = [collector.collect(5) for _ in range(3)]  # episodes and autoreset rows across rollouts
    # 15 steps per env: episodes of 3 (+ an autoreset row) and of 2 (truncated, + its autoreset row).
    assert assert_initial_exactly_at_episode_starts(seen) == 4 + 5
    autoreset = [obs for obs, *_ in seen if (torch.remainder(obs, 10) == 3).any()]
    assert autoreset  # the autoreset rows read the ended episode's state (the bootstrap's), not zeros
    for batch in rollouts:  # the rollout records where episodes start, as the update will replay them
        assert torch.equal(batch.starts[1:], ~batch.valid)
        assert batch.initial_state.shape == (2, policy.state_size)
    envs.close()


@pytest.mark.parametrize("kind", KINDS)
def test_evaluation_starts_every_episode_from_the_initial_state_and_leaves_training_alone(kind):
    policy = counting_policy(kind)
    envs = gym.vector.SyncVectorEnv([CountingEnv, CountingEnv])
    collector = Collector(envs, policy, seed=0, device=torch.device("cpu"))
    collector.collect(4)
    training_state = collector.state.clone()
    seen = record_steps(policy)
    evaluator = Evaluator(EnvConfig(id="tests/Counting-v0", vectorization="sync"), 5, torch.device("cpu"))
    try:
        result = evaluator.evaluate(policy, deterministic=True, seed=0)
    finally:
        evaluator.close()
    assert result.lengths == [2, 3, 4, 2, 3]
    # The envs of 2 steps go on through their autoreset row into a new episode's first step (a 6th and 7th start).
    assert assert_initial_exactly_at_episode_starts(seen) == 7
    assert torch.equal(collector.state, training_state)
    envs.close()


@pytest.mark.parametrize("kind", KINDS)
def test_the_update_replays_what_acting_saw(kind):
    envs = gym.vector.SyncVectorEnv([CountingEnv, lambda: gym.wrappers.TimeLimit(CountingEnv(length=9), 2), CountingEnv])
    policy = counting_policy(kind)
    collector = Collector(envs, policy, seed=0, device=torch.device("cpu"))
    collector.collect(3)  # the next rollout starts mid-episode, from a state that is not the initial one
    seen = record_steps(policy)
    batch = collector.collect(8)
    assert (batch.initial_state != 0).any()
    acted = torch.stack([policy.memory.output(new) for *_, new in seen])
    actor_state = batch.initial_state[:, :policy.memory.state_size]
    replayed = policy.memory.replay(batch.obs[:8], batch.starts[:8], actor_state)
    torch.testing.assert_close(replayed, acted, atol=1e-6, rtol=0)
    # ... up to the state the next rollout starts from (h: the outputs; c took part in them)
    torch.testing.assert_close(replayed[-1], policy.memory.output(collector.state), atol=1e-6, rtol=0)
    # PPO's algo.sequence_length: pieces replayed from the states recorded before their first steps
    # are the same steps (pieces of 2 and 4 steps; a piece may begin at an episode start or inside one).
    assert torch.equal(batch.states[0], batch.initial_state)
    for length in (2, 4):
        states = batch.states[::length, :, :policy.memory.state_size].transpose(0, 1).flatten(0, 1)
        pieces = policy.memory.replay(local_pieces(batch.obs[:8], length), local_pieces(batch.starts[:8], length),
                                      states)
        torch.testing.assert_close(pieces, local_pieces(acted, length), atol=1e-6, rtol=0)
    envs.close()


# ---- sequences of one step are the feed-forward update -----------------------------------------------
class FeedForward(torch.nn.Module):
    """A recurrent policy whose every step reads the initial state, as the feed-forward function it
    then is, computed directly with torch.nn.LSTMCell / GRUCell on its weights."""

    recurrent = False
    obs_norm = return_norm = encoder = None
    has_critic = True

    def __init__(self, policy: PolicyNetwork):
        super().__init__()
        self.inner = policy
        self.cells = [self._torch_cell(m) for m in (policy.memory, policy.critic_memory)]

    @staticmethod
    def _torch_cell(memory: RecurrentCell):
        layer = memory.layer
        cell = (torch.nn.LSTMCell if memory.lstm else torch.nn.GRUCell)(layer.input_size, memory.hidden)
        for name, weight in zip(("weight_ih", "weight_hh", "bias_ih", "bias_hh"), memory.weights(), strict=True):
            setattr(cell, name, weight)  # the same Parameter objects
        return cell

    def _hidden(self, cell, obs):
        zeros = torch.zeros(obs.shape[0], cell.hidden_size)
        out = cell(obs, (zeros, zeros)) if isinstance(cell, torch.nn.LSTMCell) else cell(obs, zeros)
        return out[0] if isinstance(out, tuple) else out

    def evaluate_rollout(self, obs, acting_rows):
        policy = self.inner
        features = run_mlp(policy.trunk, self._hidden(self.cells[0], obs))
        critic = run_mlp(policy.critic_trunk, self._hidden(self.cells[1], obs))
        return policy.actor.forward(features[:acting_rows]), run_mlp(policy.critic, critic).squeeze(-1)

    def forward(self, obs):
        return self.evaluate_rollout(obs, obs.shape[0])


def every_step_starts(T: int, N: int, state_size: int) -> Rollout:
    g = torch.Generator().manual_seed(5)
    valid = torch.ones(T, N, dtype=torch.bool)
    done = torch.zeros(T, N, dtype=torch.bool)
    done[0, 1] = True
    return Rollout(obs=torch.randn(T + 1, N, 4, generator=g), actions=torch.randint(0, 2, (T, N), generator=g),
                   rewards=torch.rand(T, N, generator=g), terminated=done.clone(), done=done, valid=valid,
                   steps=T * N, episodes=EpisodeStats(), starts=torch.ones(T + 1, N, dtype=torch.bool),
                   states=torch.randn(T, N, state_size, generator=g))  # read nowhere: every step starts anew


class Given:
    def __init__(self, algorithm, batch):
        self.algorithm, self.batch = algorithm, batch

    def collect(self, max_episodes=None):
        return self.batch

    def __getattr__(self, name):
        return getattr(self.algorithm, name)


def one_update(config, policy, batch):
    algorithm = make_algorithm(config.algo, policy, None, config)
    learner = Learner(Agent(envs=None, policy=policy, collector=None, algorithm=Given(algorithm, batch)),
                      build_optimizer(config.algo, policy.parameters()), config.algo.max_grad_norm)
    terms = learner.update().terms
    return terms, torch.cat([p.grad.flatten() for p in policy.parameters()]).clone(), \
        torch.cat([p.detach().flatten() for p in policy.parameters()])


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("algo", [
    ("algo=a2c", "algo.n_steps=4", "env.num_envs=6", "algo.entropy_coef=0.01"),
    # n_steps 1: each env column is one step; 2 epochs of 3 minibatches of 2 columns (= 2 rows)
    ("algo=ppo", "algo.n_steps=1", "env.num_envs=6", "algo.batch_size=2", "algo.n_epochs=2", "algo.lr=0.01"),
], ids=["a2c", "ppo"])
def test_sequences_of_one_step_are_the_feed_forward_update(kind, algo):
    config = load_config(compose_config(*SMOKE, *algo, f"model.recurrent={kind}", "model.recurrent_hidden=8",
                                        "model.shared=false", "model.hidden=[16]", "model.critic_hidden=[]"))
    T, N = config.algo.n_steps, config.env.num_envs
    space = gym.spaces.Box(-1.0, 1.0, (4,))
    seed_everything(0)
    recurrent = build_policy(config.model, space, gym.spaces.Discrete(2), config.algo)
    seed_everything(0)
    twin = build_policy(config.model, space, gym.spaces.Discrete(2), config.algo)
    batch = every_step_starts(T, N, recurrent.state_size)
    start = torch.cat([p.detach().flatten() for p in recurrent.parameters()]).clone()
    terms, grads, params = one_update(config, recurrent, batch)
    ff_terms, ff_grads, ff_params = one_update(config, FeedForward(twin), batch)
    assert (params - start).abs().max() > 1e-4  # a real step
    torch.testing.assert_close(grads, ff_grads, atol=1e-5, rtol=1e-4)
    # (Adam's steps magnify float rounding where a gradient is tiny: well under one step of lr 0.01 apart)
    torch.testing.assert_close(params, ff_params, atol=1e-5, rtol=0)
    assert terms["value_loss"] == pytest.approx(ff_terms["value_loss"], rel=1e-5)


# ---- exports play whole episodes as the checkpoint does ----------------------------------------------
def play(policy, env_cfg: EnvConfig, step_export, size: int, episodes: int = 2, seed: int = 3) -> int:
    """Play ``episodes`` whole episodes per env with the checkpoint's policy; at each step the export
    (``step_export(obs, state) -> (action, new_state)``, reset to zeros at episode starts) must pick
    the same action. Returns the steps compared."""
    envs = make_vec_env(env_cfg, 3)
    to_env = EnvActions(envs.single_action_space)
    memory = EpisodeMemory(policy, 3)
    exported = torch.zeros(3, size)
    finished, compared = np.zeros(3, dtype=int), 0
    obs, _ = envs.reset(seed=seed)
    try:
        with torch.inference_mode():
            while (finished < episodes).any():
                obs_t = torch.as_tensor(obs, dtype=torch.float32)
                starts = torch.from_numpy(memory.start.copy())
                action = memory.act(obs_t, deterministic=True)
                exported = torch.where(starts.unsqueeze(-1), torch.zeros_like(exported), exported)
                exported_action, exported = step_export(obs_t, exported)
                assert np.array_equal(np.asarray(exported_action), action.numpy()), compared
                compared += 3
                obs, _, terminated, truncated, _ = envs.step(to_env(action))
                finished += (terminated | truncated) & ~memory.pending
                memory.stepped(terminated | truncated)
    finally:
        envs.close()
    return compared


@pytest.fixture(scope="module")
def recurrent_run(tmp_path_factory):
    from rlgrad.run import train

    directory = tmp_path_factory.mktemp("recurrent") / "run"
    train(compose_config(*SMOKE, "algo=ppo", "env=cartpole_novel", "total_steps=600", "algo.n_epochs=2",
                         "algo.batch_size=64", "model.recurrent_hidden=16", "model.normalize_obs=true"), directory)
    return directory


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
@pytest.mark.parametrize("fmt", ["torchscript", "onnx"])
def test_an_export_plays_whole_episodes_as_the_checkpoint_does(recurrent_run, fmt, tmp_path):
    from rlgrad.artifacts import load_trained_policy
    from rlgrad.commands.export import export_run, load_exported

    path = export_run(recurrent_run, format=fmt, checkpoint="last", out=tmp_path / f"policy.{fmt}")
    trained = load_trained_policy(recurrent_run, "last")
    run = load_exported(path, fmt)
    size = trained.policy.memory.state_size
    if fmt == "torchscript":
        loaded = torch.jit.load(str(path))
        assert torch.equal(loaded.initial_state(5), torch.zeros(5, size))

    def step_export(obs, state):
        action, _probs, new_state = run(obs, state)
        return action, torch.as_tensor(new_state)

    assert play(trained.policy, trained.config.env, step_export, size) > 30


# ---- MaskVelocity -------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id, masked", [("CartPole-v1", [1, 3]), ("Pendulum-v1", [2]),
                                            ("MountainCarContinuous-v0", [1])])
def test_mask_velocity_zeroes_the_velocities(env_id, masked):
    plain = make_vec_env(EnvConfig(id=env_id, vectorization="sync"), 2)
    hidden = make_vec_env(EnvConfig(id=env_id, vectorization="sync", wrappers=["MaskVelocity"]), 2)
    try:
        for envs in (plain, hidden):
            envs.reset(seed=4)
        for _ in range(5):
            action = plain.action_space.sample()
            full, *_ = plain.step(action)
            seen, *_ = hidden.step(action)
        kept = [i for i in range(full.shape[1]) if i not in masked]
        assert (seen[:, masked] == 0).all() and (full[:, masked] != 0).any()
        np.testing.assert_array_equal(seen[:, kept], full[:, kept])
        assert hidden.single_observation_space == plain.single_observation_space
    finally:
        plain.close()
        hidden.close()


def test_the_novel_presets_are_recurrent_where_the_algorithm_can_be():
    ppo = load_config(compose_config("algo=ppo", "env=cartpole_novel"))
    assert ppo.env.wrappers == ["MaskVelocity"] and ppo.env.name == "cartpole_novel"
    assert (ppo.model.recurrent, ppo.model.recurrent_hidden, ppo.model.hidden) == ("lstm", 64, [64])
    assert ppo.model.normalize_obs and ppo.model.init == "default" and not ppo.model.shared
    # 16 envs x 32 steps in minibatches of 8 whole sequences (the zoo's 256 rows), gamma 0.99
    assert (ppo.algo.n_steps, ppo.algo.batch_size, ppo.env.num_envs, ppo.total_steps) == (32, 256, 16, 100_000)
    assert ppo.algo.gamma == 0.99
    pendulum = load_config(compose_config("algo=ppo", "env=pendulum_novel"))
    assert (pendulum.model.recurrent, pendulum.algo.normalize_reward, pendulum.model.sde) == ("lstm", True, True)
    assert pendulum.algo.reward_stats_first and not pendulum.model.normalize_obs
    # 4 envs x 1024 steps, minibatches of one 128-step piece of one env's sequence
    assert (pendulum.algo.n_steps, pendulum.algo.batch_size, pendulum.algo.sequence_length) == (1024, 128, 128)
    assert load_config(compose_config("algo=reinforce", "env=cartpole_novel")).model.recurrent == "none"


def test_rlgrad_eval_records_a_recurrent_policys_video(recurrent_run):
    from rlgrad.commands.eval import evaluate_run

    record = evaluate_run(recurrent_run, checkpoint="last", episodes=2, video=True)
    assert len(record["returns"]) == 2 and record["video"] and "_return_" in record["video"]


@pytest.mark.filterwarnings("ignore:`torch.jit.load` is deprecated:DeprecationWarning")
def test_a_continuous_recurrent_policy_exports_with_its_state(tmp_path):
    from rlgrad.commands.export import export_run
    from rlgrad.run import train

    run = tmp_path / "pendulum"
    train(compose_config(*SMOKE, "algo=ppo", "env=pendulum_novel", "total_steps=300", "algo.n_steps=16",
                         "algo.batch_size=16", "algo.sequence_length=null", "algo.n_epochs=1", "model.recurrent=gru", "model.recurrent_hidden=8"),
          run)
    for fmt in ("torchscript", "onnx"):  # each checked against the checkpoint over sequences as it is written
        path = export_run(run, format=fmt, checkpoint="last", out=tmp_path / f"policy.{fmt}")
        assert path.is_file()
    loaded = torch.jit.load(str(tmp_path / "policy.torchscript"))
    action, state = loaded(torch.zeros(3, 3), loaded.initial_state(3))
    assert action.shape == (3, 1) and state.shape == (3, 8) and (action.abs() <= 2).all()
    single, single_state = loaded(torch.zeros(3), loaded.initial_state(1)[0])  # one unbatched observation
    torch.testing.assert_close(single, action[0])
    assert single_state.shape == (8,)
