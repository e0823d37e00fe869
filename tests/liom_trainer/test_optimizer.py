"""FlatAdam takes the same steps as torch's Adam with clip_grad_norm_ on the separate tensors."""

from __future__ import annotations

import subprocess
import sys

import pytest
import torch
from torch import nn

from liom_trainer.optimizer import FlatAdam, ParameterGroup


def _modules(seed: int) -> tuple[nn.Module, nn.Module]:
    torch.manual_seed(seed)
    return nn.Sequential(nn.Linear(4, 8), nn.Linear(8, 3)), nn.Linear(3, 2)


@pytest.mark.parametrize('gradient_scale', [1e-3, 10.0])  # below and above the clip
@pytest.mark.parametrize('beta1', [0.9, 0.99])  # the second group's; the first keeps torch's
def test_flat_adam_matches_torch_adam_with_clipping(gradient_scale, beta1):
    flat_modules, reference_modules = _modules(0), _modules(0)
    flat = FlatAdam(
        [
            ParameterGroup(list(flat_modules[0].parameters()), 1e-2, 0.5),
            ParameterGroup(list(flat_modules[1].parameters()), 3e-2, None, beta1),
        ]
    )
    reference = torch.optim.Adam(
        [
            {'params': list(reference_modules[0].parameters()), 'lr': 1e-2},
            {'params': list(reference_modules[1].parameters()), 'lr': 3e-2, 'betas': (beta1, 0.999)},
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


def test_flat_adam_steps_bit_for_bit_as_torch_fused_adam_also_at_a_zero_rate():
    # The grid's runs span revisions from before and after FlatAdam called the kernel itself.
    flat_modules, reference_modules = _modules(0), _modules(0)
    flat = FlatAdam(
        [
            ParameterGroup(list(flat_modules[0].parameters()), 1e-2, 0.5),
            ParameterGroup(list(flat_modules[1].parameters()), 3e-2, None),
        ],
        eps=1e-5,
    )
    # The same packing with torch's optimiser on the flat tensors: what FlatAdam wrapped before.
    packed = FlatAdam(
        [
            ParameterGroup(list(reference_modules[0].parameters()), 1e-2, 0.5),
            ParameterGroup(list(reference_modules[1].parameters()), 3e-2, None),
        ]
    )
    reference = torch.optim.Adam(
        [{'params': [packed.flat[0]], 'lr': 1e-2}, {'params': [packed.flat[1]], 'lr': 3e-2}],
        eps=1e-5,
        fused=True,
    )
    generator = torch.Generator().manual_seed(1)
    for step in range(6):
        x = torch.randn(6, 4, generator=generator)
        skipped = step % 3 == 2  # the actor-critic's group held still, as offline training does
        for (first, second), optimizer in ((flat_modules, flat), (reference_modules, packed)):
            optimizer.zero_grad()
            second(first(x)).pow(2).sum().backward()
        flat.step(skip=(0,) if skipped else ())
        packed.clip_gradients()
        reference.param_groups[0]['lr'] = 0.0 if skipped else 1e-2
        reference.step()
    for group in (0, 1):
        torch.testing.assert_close(flat.flat[group], packed.flat[group], rtol=0, atol=0)
        state = flat.state[group]
        assert state is not None
        theirs = reference.state[packed.flat[group]]
        torch.testing.assert_close(state.exp_avg, theirs['exp_avg'], rtol=0, atol=0)
        torch.testing.assert_close(state.exp_avg_sq, theirs['exp_avg_sq'], rtol=0, atol=0)
        assert flat.steps_taken(group) == int(theirs['step']) == 6


def test_training_steps_do_not_import_the_compiler():
    # torch.optim's methods import TorchDynamo (about 3 s of CPU) on first use; FlatAdam does not.
    code = (
        'import sys, torch\n'
        'from torch import nn\n'
        'from liom_trainer.optimizer import FlatAdam, ParameterGroup\n'
        'layer = nn.Linear(3, 2)\n'
        'adam = FlatAdam([ParameterGroup(list(layer.parameters()), 1e-3, 0.5)])\n'
        'layer(torch.ones(4, 3)).sum().backward()\n'
        'adam.step()\n'
        'assert adam.steps_taken(0) == 1\n'
        "print('torch._dynamo' in sys.modules)\n"
    )
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == 'False', done.stdout + done.stderr
