"""The paper's loss terms: MMD (eq. 3), GAE (Appendix D), A2C (eq. 8) and the VAE loss (eq. 9)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from liom_agent_node.distributions import MultiCategorical

__all__ = [
    'A2CLoss',
    'VAELoss',
    'a2c_loss',
    'gaussian_kernel',
    'generalized_advantages',
    'imq_kernel',
    'mmd',
    'vae_loss',
]


def _squared_distances(x: Tensor, y: Tensor) -> Tensor:
    return ((x * x).sum(-1, keepdim=True) + (y * y).sum(-1) - 2.0 * x @ y.T).clamp(min=0.0)


def gaussian_kernel(x: Tensor, y: Tensor, scale: float) -> Tensor:
    """k(x, y) = exp(-||x - y||^2 / scale) for every pair of rows: (n, d), (m, d) -> (n, m)."""
    return torch.exp(-_squared_distances(x, y) / scale)


def imq_kernel(x: Tensor, y: Tensor, scale: float) -> Tensor:
    """k(x, y) = scale / (scale + ||x - y||^2) for every pair of rows: (n, d), (m, d) -> (n, m)."""
    return scale / (scale + _squared_distances(x, y))


def mmd(
    q_samples: Tensor, p_samples: Tensor, scale: float | None = None, kernel_name: str = 'gaussian'
) -> Tensor:
    """D_MMD(q || p) of eq. (3), the biased (V-statistic) estimate from two sets of samples.

    Args:
        q_samples: Samples of q(z), (n, d).
        p_samples: Samples of p(z), (m, d).
        scale: The kernel's scale. For the Gaussian kernel (2 sigma^2) the default ``d`` (latent
            size) puts typical distances of N(0, I) samples (2d) at kernel values near exp(-2),
            where the kernel is neither flat nor vanishing; for the inverse multiquadratic one the
            default is ``2d``, the choice of Wasserstein auto-encoders for an N(0, I) prior.
        kernel_name: ``gaussian`` or ``imq`` (see ``config.MMD_KERNELS``).

    The estimate is exactly zero when both sets are the same samples.
    """
    if kernel_name not in ('gaussian', 'imq'):
        msg = f'unknown MMD kernel {kernel_name!r}: use gaussian or imq'
        raise ValueError(msg)
    d = float(q_samples.shape[-1])
    if scale is None:
        scale = 2.0 * d if kernel_name == 'imq' else d
    n = q_samples.shape[0]
    both = torch.cat([q_samples, p_samples])
    kernel = (imq_kernel if kernel_name == 'imq' else gaussian_kernel)(both, both, scale)
    return kernel[:n, :n].mean() + kernel[n:, n:].mean() - 2.0 * kernel[:n, n:].mean()


def generalized_advantages(
    reward: NDArray[np.float32],
    value: NDArray[np.float32],
    next_value: NDArray[np.float32],
    done: NDArray[np.bool_],
    gamma: float,
    gae_lambda: float,
) -> NDArray[np.float32]:
    """GAE(gamma, lambda) advantages of a time-major chunk.

    Computed in NumPy: it needs no gradient, and on (5, 10) arrays NumPy's per-operation cost is a
    fraction of torch's.

    Args:
        reward: r_t, (T, E).
        value: V(s_t), (T, E).
        next_value: V(s_T) of the state after the chunk, (E,).
        done: The episode ended with step t, (T, E); nothing is bootstrapped across it.
        gamma: Discount.
        gae_lambda: lambda_GAE.
    """
    not_done = 1.0 - done.astype(np.float32)
    advantages = np.empty_like(value)
    running = np.zeros_like(next_value)
    following = next_value
    for t in range(reward.shape[0] - 1, -1, -1):
        delta = reward[t] + gamma * following * not_done[t] - value[t]
        running = delta + gamma * gae_lambda * not_done[t] * running
        advantages[t] = running
        following = value[t]
    return advantages


class A2CLoss(NamedTuple):
    """Eq. (8) and its parts."""

    total: Tensor
    policy_loss: Tensor
    value_loss: Tensor
    entropy: Tensor


def a2c_loss(
    distribution: MultiCategorical,
    action: Tensor,
    value: Tensor,
    advantage: Tensor,
    returns: Tensor,
    entropy_coef: float,
    value_coef: float = 1.0,
    huber_delta: float = 0.0,
) -> A2CLoss:
    """-A log pi(a) + c 1/2 (R - V)^2 - beta H(pi), averaged over the batch.

    ``advantage`` and the value target ``returns`` carry no gradient. With ``huber_delta`` > 0 the
    value term minimised is the Huber loss: 1/2 (R - V)^2 where |R - V| <= delta, linear beyond, so
    one large value error moves the shared trunk no more than an error of delta would. The
    ``value_loss`` reported is 1/2 (R - V)^2 either way.
    """
    policy_loss = -(advantage.detach() * distribution.log_prob(action)).mean()
    value_loss = 0.5 * (returns.detach() - value).pow(2).mean()
    minimised = value_loss
    if huber_delta > 0:
        minimised = torch.nn.functional.huber_loss(value, returns.detach(), delta=huber_delta)
    entropy = distribution.entropy().mean()
    total = policy_loss + value_coef * minimised - entropy_coef * entropy
    return A2CLoss(total, policy_loss, value_loss, entropy)


class VAELoss(NamedTuple):
    """Eq. (9) and its parts."""

    total: Tensor
    observation_reconstruction: Tensor
    """-log p_u(o-1 | z) up to a constant: 1/2 squared error summed over dimensions."""
    action_reconstruction: Tensor
    """-log p_u(a-1 | o-1, z), summed over action components."""
    mmd: Tensor
    """D_MMD(q(z) || N(0, I))."""


def vae_loss(
    reconstructed_observation: Tensor,
    opponent_observation: Tensor,
    action_distribution: MultiCategorical,
    opponent_action: Tensor,
    z: Tensor,
    prior_samples: Tensor,
    mmd_weight: float,
    mmd_scale: float | None = None,
    action_weight: float = 1.0,
    mmd_kernel: str = 'gaussian',
) -> VAELoss:
    """Reconstruction of o-1 and (weighted) a-1 plus lambda * MMD, averaged over the batch rows."""
    observation_term = 0.5 * (reconstructed_observation - opponent_observation).pow(2).sum(-1).mean()
    action_term = -action_distribution.log_prob(opponent_action).mean()
    mmd_term = mmd(z, prior_samples, mmd_scale, mmd_kernel)
    total = observation_term + action_weight * action_term + mmd_weight * mmd_term
    return VAELoss(total, observation_term, action_term, mmd_term)
