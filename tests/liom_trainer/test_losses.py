"""The loss terms against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from liom_agent_node.distributions import MultiCategorical
from liom_trainer.losses import a2c_loss, gaussian_kernel, generalized_advantages, imq_kernel, mmd


def test_gaussian_kernel_matches_its_formula():
    x = torch.tensor([[0.0, 0.0], [1.0, 2.0]])
    y = torch.tensor([[1.0, 0.0]])
    kernel = gaussian_kernel(x, y, scale=2.0)
    assert kernel.shape == (2, 1)
    assert kernel[0, 0].item() == pytest.approx(math.exp(-1.0 / 2.0))
    assert kernel[1, 0].item() == pytest.approx(math.exp(-4.0 / 2.0))


def test_mmd_matches_a_hand_computation():
    # One-dimensional samples q = {0, 1}, p = {2}; kernel exp(-d^2 / 1) (scale = latent size 1).
    q = torch.tensor([[0.0], [1.0]])
    p = torch.tensor([[2.0]])
    k = math.exp
    within_q = (k(0) + k(-1) + k(-1) + k(0)) / 4
    within_p = k(0)
    across = (k(-4) + k(-1)) / 2
    assert mmd(q, p).item() == pytest.approx(within_q + within_p - 2 * across, rel=1e-6)


def test_mmd_default_scale_is_the_latent_size():
    generator = torch.Generator().manual_seed(0)
    q, p = torch.randn(7, 4, generator=generator), torch.randn(5, 4, generator=generator)
    assert mmd(q, p).item() == pytest.approx(mmd(q, p, scale=4.0).item())
    assert mmd(q, p).item() != pytest.approx(mmd(q, p, scale=1.0).item())


def test_imq_kernel_matches_its_formula_and_its_default_scale_is_twice_the_latent_size():
    x, y = torch.tensor([[0.0, 0.0, 0.0], [1.0, 2.0, 2.0]]), torch.tensor([[0.0, 0.0, 3.0]])
    np.testing.assert_allclose(imq_kernel(x, y, 6.0).numpy(), [[6 / (6 + 9)], [6 / (6 + 6)]], rtol=1e-6)
    q, p = torch.randn(20, 3, generator=torch.Generator().manual_seed(1)), torch.zeros(5, 3)
    assert mmd(q, p, kernel_name='imq').item() == pytest.approx(mmd(q, p, 6.0, 'imq').item())
    with pytest.raises(ValueError, match="unknown MMD kernel 'laplace'"):
        mmd(q, p, kernel_name='laplace')


def test_only_the_heavy_tailed_kernel_pulls_far_samples_back_towards_the_prior():
    # Embedding means drifted 50 units off N(0, I) (as in a run whose encoder escaped): the
    # Gaussian kernel between them and every prior sample underflows, and so does its pull.
    generator = torch.Generator().manual_seed(0)
    prior = torch.randn(200, 15, generator=generator)
    start = torch.randn(200, 15, generator=generator) + 50.0
    inwards = {}
    for kernel_name in ('gaussian', 'imq'):
        far = start.clone().requires_grad_()
        mmd(far, prior, kernel_name=kernel_name).backward()
        assert far.grad is not None
        # The within-q term only spreads the samples (its gradients sum to zero, up to rounding);
        # the pull on their mean is the cross term's. > 0: a descent step moves the mean inwards.
        inwards[kernel_name] = (far.grad.sum(0) @ start.mean(0)).item()
    assert inwards['imq'] > 0
    assert abs(inwards['gaussian']) < inwards['imq'] / 100


def test_mmd_is_zero_for_identical_samples_and_grows_with_a_shift():
    samples = torch.randn(50, 15, generator=torch.Generator().manual_seed(1))
    assert mmd(samples, samples.clone()).item() == pytest.approx(0.0, abs=1e-6)
    shifted = [mmd(samples + shift, samples).item() for shift in (0.5, 1.0, 2.0)]
    assert 0.0 < shifted[0] < shifted[1] < shifted[2]


def test_gae_matches_a_hand_computation_across_an_episode_end():
    gamma, lam = 0.9, 0.8
    reward = np.array([[1.0], [2.0], [3.0]], np.float32)
    value = np.array([[0.5], [1.0], [1.5]], np.float32)
    next_value = np.array([4.0], np.float32)
    done = np.array([[False], [True], [False]])
    # Step 2 bootstraps from the value after the chunk; step 1 ends its episode; step 0 sees step 1.
    delta2 = 3.0 + gamma * 4.0 - 1.5
    delta1 = 2.0 - 1.0
    delta0 = 1.0 + gamma * 1.0 - 0.5
    expected = [delta0 + gamma * lam * delta1, delta1, delta2]
    advantage = generalized_advantages(reward, value, next_value, done, gamma, lam)
    np.testing.assert_allclose(advantage[:, 0], expected, rtol=1e-6)


def test_gae_with_lambda_one_is_the_discounted_return_minus_value():
    rng = np.random.default_rng(2)
    reward = rng.normal(size=(6, 3)).astype(np.float32)
    value = rng.normal(size=(6, 3)).astype(np.float32)
    next_value = rng.normal(size=3).astype(np.float32)
    done = np.zeros((6, 3), np.bool_)
    advantage = generalized_advantages(reward, value, next_value, done, 0.95, 1.0)
    returns = next_value.copy()
    for t in range(5, -1, -1):
        returns = reward[t] + 0.95 * returns
        np.testing.assert_allclose(advantage[t], returns - value[t], rtol=1e-5, atol=1e-5)


def test_a2c_loss_terms():
    logits = torch.tensor([[0.0, 1.0], [2.0, 0.0]], requires_grad=True)
    distribution = MultiCategorical(logits, (2,))
    action = torch.tensor([[1], [0]])
    value = torch.tensor([0.5, -0.5], requires_grad=True)
    advantage = torch.tensor([1.0, -2.0])
    returns = torch.tensor([1.5, -2.5])
    loss = a2c_loss(distribution, action, value, advantage, returns, entropy_coef=0.1, value_coef=1.0)
    log_p = torch.log_softmax(logits.detach(), -1)
    expected_policy = -(1.0 * log_p[0, 1] + -2.0 * log_p[1, 0]) / 2
    expected_value = 0.5 * ((1.5 - 0.5) ** 2 + (-2.5 + 0.5) ** 2) / 2
    entropy = -(log_p.exp() * log_p).sum(-1).mean()
    assert loss.policy_loss.item() == pytest.approx(expected_policy.item())
    assert loss.value_loss.item() == pytest.approx(expected_value)
    assert loss.total.item() == pytest.approx((expected_policy + expected_value - 0.1 * entropy).item())


def test_the_huber_value_loss_moves_the_value_by_the_clipped_error_and_reports_half_the_squared_error():
    value = torch.tensor([0.0, 0.0, 0.0], requires_grad=True)
    returns = torch.tensor([0.5, -3.0, 10.0])
    distribution = MultiCategorical(torch.zeros(3, 2), (2,))
    action = torch.zeros(3, 1, dtype=torch.int64)
    loss = a2c_loss(distribution, action, value, torch.zeros(3), returns, 0.0, 1.0, huber_delta=1.0)
    loss.total.backward()
    assert value.grad is not None
    # d/dV of the mean Huber loss: -clip(R - V, -1, 1) / n.
    torch.testing.assert_close(value.grad, torch.tensor([-0.5, 1.0, -1.0]) / 3)
    torch.testing.assert_close(loss.value_loss, (0.5 * returns.pow(2)).mean())
