"""The rollout's numpy actor (rlgrad.numpy_actor) against the policy's torch path, for every shape it covers."""

import gymnasium as gym
import pytest
import torch
from test_analytic import CONTINUOUS, DISCRETE, policy_for

from rlgrad.numpy_actor import NumpyActor

BYTES = gym.spaces.Box(0, 255, (12,), dtype="uint8")

COVERED = [
    (DISCRETE, ()),  # separate 64-64 tanh networks
    (DISCRETE, ("model.activation=relu", "model.hidden=[32,16]", "model.normalize_obs=true")),
    (DISCRETE, ("model.shared=true", "model.critic_hidden=[16]")),
    (CONTINUOUS, ("model.normalize_obs=true", "model.log_std_init=-0.5")),
    (CONTINUOUS, ("model.shared=true", "model.activation=relu")),
    ((BYTES, gym.spaces.Discrete(3)), ()),  # flattened frames, as bytes
    ((gym.spaces.Box(-1.0, 1.0, (3,)), gym.spaces.Box(-1.0, 1.0, (1,))), ("model=mlp",)),  # no critic (REINFORCE's)
]


def observations(space, rows, generator):
    if space.dtype == "uint8":
        return torch.randint(0, 256, (rows, space.shape[0]), generator=generator, dtype=torch.uint8)
    return torch.randn(rows, space.shape[0], generator=generator) * 2


@pytest.mark.parametrize("spaces,overrides", COVERED)
@pytest.mark.parametrize("rows", [1, 8])
def test_the_numpy_actor_samples_the_torch_paths_actions(spaces, overrides, rows):
    policy, _ = policy_for(spaces, *overrides)
    if policy.obs_norm is not None:  # statistics away from 0 and 1, some observations clipped
        policy.obs_norm.mean.uniform_(-0.5, 0.5)
        policy.obs_norm.var.uniform_(0.01, 3.0)
    actor = NumpyActor.for_policy(policy, rows)
    assert actor is not None
    obs = observations(spaces[0], rows, torch.Generator().manual_seed(2))
    for step in range(20):  # the same draws from the same generator state: the same actions
        with torch.inference_mode():
            expected = policy.act(obs, generator=torch.Generator().manual_seed(step))
        got = actor.act(obs, generator=torch.Generator().manual_seed(step))
        assert got.dtype == expected.dtype and got.shape == expected.shape
        if got.dtype == torch.long:
            assert torch.equal(got, expected)
        else:
            torch.testing.assert_close(got, expected, rtol=1e-5, atol=1e-6)


def test_the_numpy_actor_reads_the_parameters_as_they_are_updated():
    # Views of the tensors' memory: an optimizer step (in place) changes the actions at once.
    policy, optimizer = policy_for(CONTINUOUS)
    actor = NumpyActor.for_policy(policy, 4)
    obs = torch.randn(4, 5)
    before = actor.act(obs, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        policy.actor.mean.bias.add_(1.0)
    after = actor.act(obs, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(after, before + 1.0)


@pytest.mark.parametrize("spaces,overrides", [
    (CONTINUOUS, ("model.sde=true",)),  # gSDE's held noise
    (DISCRETE, ("model.recurrent=gru", "model.hidden=[]")),
    (DISCRETE, ("model.activation=elu",)),
    ((gym.spaces.Box(0, 255, (10, 10, 3), dtype="uint8"), gym.spaces.Discrete(3)), ()),  # a CNN
])
def test_other_policies_act_through_torch(spaces, overrides):
    policy, _ = policy_for(spaces, *overrides)
    assert NumpyActor.for_policy(policy, 1) is None
    assert NumpyActor.for_policy(policy.double(), 1) is None


def test_a_product_openblas_would_thread_goes_through_torch():
    policy, _ = policy_for(DISCRETE)  # 64-64 layers: 64 x 64 x 64 multiply-adds, the single-thread limit
    assert NumpyActor.for_policy(policy, 64) is not None
    assert NumpyActor.for_policy(policy, 65) is None
