"""Independent categoricals over concatenated logits agree with torch's Categorical per component."""

from __future__ import annotations

import pytest
import torch
from torch.distributions import Categorical

from liom_agent_node.distributions import MultiCategorical


def random_case(
    sizes: tuple[int, ...], batch: tuple[int, ...], seed: int = 0
) -> tuple[torch.Tensor, torch.Tensor, list[Categorical]]:
    generator = torch.Generator().manual_seed(seed)
    logits = 2.0 * torch.randn(*batch, sum(sizes), generator=generator)
    action = torch.stack([torch.randint(0, size, batch, generator=generator) for size in sizes], dim=-1)
    components = [Categorical(logits=chunk) for chunk in logits.split(sizes, dim=-1)]
    return logits, action, components


@pytest.mark.parametrize('sizes', [(5, 5), (5,), (2, 3, 4)])
@pytest.mark.parametrize('batch', [(6,), (3, 4)])
def test_log_prob_and_entropy_are_sums_over_components(sizes, batch):
    logits, action, components = random_case(sizes, batch)
    distribution = MultiCategorical(logits, sizes)
    expected_log_prob = sum(c.log_prob(action[..., k]) for k, c in enumerate(components))
    expected_entropy = sum(c.entropy() for c in components)
    log_prob = distribution.log_prob(action)
    assert log_prob.shape == batch
    torch.testing.assert_close(log_prob, expected_log_prob)
    torch.testing.assert_close(distribution.entropy(), expected_entropy)


def test_log_probs_are_normalised_per_component():
    sizes = (5, 5)
    logits, _, components = random_case(sizes, (6,))
    log_probs = MultiCategorical(logits, sizes).log_probs
    assert len(log_probs) == 2
    for log_p, component in zip(log_probs, components, strict=True):
        torch.testing.assert_close(log_p.exp().sum(-1), torch.ones(6))
        torch.testing.assert_close(log_p, component.logits)


def test_log_prob_of_every_joint_action_sums_to_one():
    sizes = (5, 5)
    logits = torch.randn(1, 10, generator=torch.Generator().manual_seed(3))
    distribution = MultiCategorical(logits.expand(25, 10), sizes)
    joint = torch.cartesian_prod(torch.arange(5), torch.arange(5))
    torch.testing.assert_close(distribution.log_prob(joint).exp().sum(), torch.tensor(1.0))


@pytest.mark.parametrize('sizes', [(5, 5), (2, 3, 4)])
def test_mode_is_the_argmax_of_each_component(sizes):
    logits, _, _ = random_case(sizes, (3, 4), seed=1)
    mode = MultiCategorical(logits, sizes).mode()
    assert mode.shape == (3, 4, len(sizes))
    expected = torch.stack([chunk.argmax(-1) for chunk in logits.split(sizes, dim=-1)], dim=-1)
    assert torch.equal(mode, expected)


def test_mode_of_a_single_component_keeps_the_component_axis():
    logits = torch.tensor([[0.0, 3.0, 1.0, -1.0, 2.0], [5.0, 0.0, 0.0, 0.0, 6.0]])
    mode = MultiCategorical(logits, (5,)).mode()
    assert torch.equal(mode, torch.tensor([[1], [4]]))


def test_mode_of_known_logits():
    logits = torch.tensor([[0.0, 0.0, 9.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]])
    assert torch.equal(MultiCategorical(logits, (5, 5)).mode(), torch.tensor([[2, 0]]))


def test_mode_is_accepted_by_log_prob():
    sizes = (5, 5)
    logits, _, components = random_case(sizes, (6,), seed=2)
    distribution = MultiCategorical(logits, sizes)
    mode = distribution.mode()
    expected = sum(c.logits.max(-1).values for c in components)
    torch.testing.assert_close(distribution.log_prob(mode), expected)


@pytest.mark.parametrize(('width', 'sizes'), [(9, (5, 5)), (11, (5, 5)), (4, (5,))])
def test_bad_logits_width_is_refused(width, sizes):
    with pytest.raises(
        ValueError, match=rf'logits have {width} entries, action components .* need {sum(sizes)}'
    ):
        MultiCategorical(torch.zeros(2, width), sizes)


def test_gradients_reach_the_logits():
    logits = torch.randn(4, 10, requires_grad=True)
    distribution = MultiCategorical(logits, (5, 5))
    (
        distribution.log_prob(torch.zeros(4, 2, dtype=torch.int64)).sum() + distribution.entropy().sum()
    ).backward()
    assert logits.grad is not None
    assert logits.grad.abs().sum() > 0
