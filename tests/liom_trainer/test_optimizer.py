"""FlatAdam takes the same steps as torch's Adam with clip_grad_norm_ on the separate tensors."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from liom_trainer.optimizer import FlatAdam, ParameterGroup


def _modules(seed: int) -> tuple[nn.Module, nn.Module]:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(4, 8), nn.Linear(8, 3)), nn.Linear(3, 2)


@pytest.mark.parametrize('gradient_scale', [1e-3, 10.0])  # below and above the clip
def test_flat_adam_matches_torch_adam_with_clipping(gradient_scale):
    flat_modules, reference_modules = _modules(0), _modules(0)
    flat = FlatAdam(
        [
            ParameterGroup(list(flat_modules[0].parameters()), 1e-2, 0.5),
            ParameterGroup(list(flat_modules[1].parameters()), 3e-2, None),
        ]
    )
    reference = torch.optim.Adam(
        [
            {'params': list(reference_modules[0].parameters()), 'lr': 1e-2},
            {'params': list(reference_modules[1].parameters()), 'lr': 3e-2},
        ]
    )
    generator = torch.Generator().manual_seed(1)
    for _ in range(5):
        x = torch.randn(6, 4, generator=generator) * gradient_scale
        for (first, second), zero in (
            (flat_modules, flat.zero_grad),
            (reference_modules, reference.zero_grad),
        ):
            zero()
            second(first(x)).pow(2).sum().backward()
        nn.utils.clip_grad_norm_(list(reference_modules[0].parameters()), 0.5)
        flat.step()
        reference.step()
    for mine, theirs in zip(
        [*flat_modules[0].parameters(), *flat_modules[1].parameters()],
        [*reference_modules[0].parameters(), *reference_modules[1].parameters()],
        strict=True,
    ):
        torch.testing.assert_close(mine, theirs)


def test_a_parameter_in_two_groups_is_refused():
    layer = nn.Linear(2, 2)
    weight = list(layer.parameters())[:1]
    with pytest.raises(ValueError, match='more than one group'):
        FlatAdam([ParameterGroup(weight, 1e-3), ParameterGroup(weight, 1e-3)])
