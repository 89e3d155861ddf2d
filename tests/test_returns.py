"""Returns and advantages against numbers worked by hand."""

import pytest
import torch

from rlgrad.returns import book_returns, gae, reward_to_go, standardize


def close(actual, expected):
    torch.testing.assert_close(actual, torch.tensor(expected, dtype=actual.dtype), atol=1e-5, rtol=0)


def test_reward_to_go_three_steps():
    # G_2 = 1, G_1 = 1 + 0.9 * 1 = 1.9, G_0 = 1 + 0.9 * 1.9 = 2.71
    close(reward_to_go(torch.tensor([1.0, 1.0, 1.0]), 0.9), [2.71, 1.9, 1.0])


def test_reward_to_go_uneven_rewards():
    # G_2 = 3, G_1 = 0 + 0.5 * 3 = 1.5, G_0 = 2 + 0.5 * 1.5 = 2.75
    close(reward_to_go(torch.tensor([2.0, 0.0, 3.0]), 0.5), [2.75, 1.5, 3.0])


def test_reward_to_go_one_step():
    close(reward_to_go(torch.tensor([5.0]), 0.99), [5.0])


def test_book_returns_three_steps():
    # The book feeds [3, 2, 1] (flipped step counter); times 0.9**t = [3, 1.8, 0.81]; / max 3.
    close(book_returns(torch.tensor([1.0, 1.0, 1.0]), 0.9), [1.0, 0.6, 0.27])


def test_book_returns_one_step():
    close(book_returns(torch.tensor([1.0]), 0.99), [1.0])


def test_book_returns_negative_rewards_keep_their_sign():
    # to-go [-3, -2, -1] * [1, .5, .25] = [-3, -1, -.25]; divided by the largest magnitude, 3.
    close(book_returns(torch.tensor([-1.0, -1.0, -1.0]), 0.5), [-1.0, -1 / 3, -1 / 12])


def test_standardize():
    out = standardize(torch.tensor([1.0, 2.0, 3.0]))
    close(out, [-1.0, 0.0, 1.0])


# A 3-step rollout of one env: rewards [1, 2, 3], V(s_t) = [0.5, 1, 2], and V(s_{t+1}) = [1, 9, 4]
# where 9 is the value of the real final observation of the episode that ends at t = 1.
REWARDS = [[1.0], [2.0], [3.0]]
VALUES = [[0.5], [1.0], [2.0]]
NEXT_VALUES = [[1.0], [9.0], [4.0]]


def run_gae(terminated, done, lam, gamma=0.9):
    t = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    return gae(t(REWARDS), t(VALUES), t(NEXT_VALUES), t(terminated), t(done), gamma, lam)


def test_terminated_episode_does_not_bootstrap():
    # t=2: 3 + .9 * 4 = 6.6; t=1 terminated: 2 + 0 = 2; t=0: 1 + .9 * 2 = 2.8
    adv, ret = run_gae([[0], [1], [0]], [[0], [1], [0]], lam=1.0)
    close(ret.squeeze(1), [2.8, 2.0, 6.6])
    close(adv.squeeze(1), [2.3, 1.0, 4.6])


def test_truncated_episode_bootstraps_from_final_observation():
    # t=1 truncated: 2 + .9 * 9 = 10.1; t=0: 1 + .9 * 10.1 = 10.09
    adv, ret = run_gae([[0], [0], [0]], [[0], [1], [0]], lam=1.0)
    close(ret.squeeze(1), [10.09, 10.1, 6.6])


def test_lambda_zero_is_one_step_td():
    # r + gamma * V(s'): 1 + .9 * 1 = 1.9, 2 + .9 * 9 = 10.1, 3 + .9 * 4 = 6.6
    _, ret = run_gae([[0], [0], [0]], [[0], [1], [0]], lam=0.0)
    close(ret.squeeze(1), [1.9, 10.1, 6.6])


def test_gae_lambda_half():
    # deltas: 1 + .9 - .5 = 1.4; 2 + 8.1 - 1 = 9.1; 3 + 3.6 - 2 = 4.6
    # A_2 = 4.6; A_1 = 9.1 (the episode ends there); A_0 = 1.4 + .9 * .5 * 9.1 = 5.495
    adv, _ = run_gae([[0], [0], [0]], [[0], [1], [0]], lam=0.5)
    close(adv.squeeze(1), [5.495, 9.1, 4.6])


def test_terminated_and_truncated_in_one_rollout_over_several_envs():
    t = lambda x: torch.tensor(x, dtype=torch.float32)  # noqa: E731
    # env 0 terminates at t=1, env 1 is truncated at t=1, env 2 never ends.
    rewards = t([[1, 1, 1], [2, 2, 2], [3, 3, 3]])
    values = t([[0.5] * 3, [1.0] * 3, [2.0] * 3])
    # Where no episode ends, V(s_{t+1}) is the next row's V(s_t): env 2 has 2, not 9, at t=1.
    next_values = t([[1, 1, 1], [9, 9, 2], [4, 4, 4]])
    terminated = t([[0, 0, 0], [1, 0, 0], [0, 0, 0]])
    done = t([[0, 0, 0], [1, 1, 0], [0, 0, 0]])
    _, ret = gae(rewards, values, next_values, terminated, done, 0.9, 1.0)
    close(ret[:, 0], [2.8, 2.0, 6.6])
    close(ret[:, 1], [10.09, 10.1, 6.6])
    # env 2: 6.6; 2 + .9 * 6.6 = 7.94; 1 + .9 * 7.94 = 8.146
    close(ret[:, 2], [8.146, 7.94, 6.6])


def test_gae_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="gae takes"):
        gae(torch.zeros(3, 2), torch.zeros(3, 2), torch.zeros(3, 1), torch.zeros(3, 2), torch.zeros(3, 2), 0.9, 1.0)
