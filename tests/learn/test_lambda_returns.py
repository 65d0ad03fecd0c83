# SPDX-License-Identifier: MIT
"""lambda_returns against hand-computed TD(lambda) returns of a tiny trajectory."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.learn.algorithms.lambda_returns import lambda_returns


def test_hand_made_trajectory_with_a_terminal_step():
    # H = 3: rewards for states 1..3, disc = gamma * cont (state 3 is terminal), values v_0..v_3
    reward = torch.tensor([1.0, 2.0, 3.0])
    disc = torch.tensor([0.9, 0.9, 0.0])
    value = torch.tensor([0.5, 1.0, 2.0, 4.0])
    # R_3 = v_3 = 4; R_2 = 3 + 0 * (...) = 3; R_1 = 2 + 0.9 (0.5 * 2 + 0.5 * 3) = 4.25;
    # R_0 = 1 + 0.9 (0.5 * 1 + 0.5 * 4.25) = 3.3625
    ret = lambda_returns(reward, disc, value, lam=0.5)
    torch.testing.assert_close(ret, torch.tensor([3.3625, 4.25, 3.0]))


def test_lambda_one_is_the_bootstrapped_discounted_sum_and_zero_the_one_step_target():
    g = torch.Generator().manual_seed(0)
    reward, disc = torch.rand(5, 3, generator=g), 0.9 + 0.1 * torch.rand(5, 3, generator=g)
    value = torch.randn(6, 3, generator=g)
    mc = torch.zeros(5, 3)
    for k in range(5):  # sum_{j>=k} (prod_{i<j, i>=k} d_i) r_j + (prod_{i>=k} d_i) v_5
        acc, w = torch.zeros(3), torch.ones(3)
        for j in range(k, 5):
            acc = acc + w * reward[j]
            w = w * disc[j]
        mc[k] = acc + w * value[5]
    torch.testing.assert_close(lambda_returns(reward, disc, value, 1.0), mc)
    torch.testing.assert_close(lambda_returns(reward, disc, value, 0.0), reward + disc * value[1:])


def test_gradients_flow_to_rewards_and_values():
    reward = torch.ones(2, 1, requires_grad=True)
    value = torch.zeros(3, 1, requires_grad=True)
    lambda_returns(reward, torch.full((2, 1), 0.5), value, 0.5).sum().backward()
    # R_1 = r_1 + 0.5 v_2; R_0 = r_0 + 0.5 (0.5 v_1 + 0.5 R_1): dSum/dr_1 = 1 + 0.25, dSum/dv_2 = 0.5 + 0.125
    torch.testing.assert_close(reward.grad[:, 0], torch.tensor([1.0, 1.25]))
    torch.testing.assert_close(value.grad[:, 0], torch.tensor([0.0, 0.25, 0.625]))


def test_bad_shapes_and_lambda_are_refused():
    with pytest.raises(ValueError, match="one more step"):
        lambda_returns(torch.zeros(3), torch.zeros(3), torch.zeros(3), 0.95)
    with pytest.raises(ValueError, match="lambda"):
        lambda_returns(torch.zeros(3), torch.zeros(3), torch.zeros(4), 1.5)
