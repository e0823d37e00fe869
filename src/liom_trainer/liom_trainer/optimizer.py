"""Parameter groups packed into flat buffers, optimised by torch's fused Adam.

The networks here are small (about 160k weights in ~30 tensors), and torch's Adam spends most of
an update on per-tensor bookkeeping. Each group's parameters (and gradients) are therefore moved
into views of one flat tensor per group; the optimiser, the clipping and the zeroing then see one
tensor per group. Arithmetic stays torch's own: ``torch.optim.Adam(fused=True)``, and
``clip_grad_norm_``'s rule applied to the one tensor.

Weight matrices are stored transposed: torch's (out, in) weight is a view of (in, out)
row-major memory. Acting and the hand-derived backward pass multiply in NumPy, where x @ W^T on a
10-row batch ran about twice as fast in an ad hoc timing when W^T is row-major (OpenBLAS); torch
reads either layout equally fast.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn

__all__ = ['FlatAdam', 'ParameterGroup']


@dataclass(frozen=True)
class ParameterGroup:
    """Parameters that share a learning rate and a gradient-norm clip."""

    parameters: Sequence[nn.Parameter]
    learning_rate: float
    max_grad_norm: float | None = None
    """Clip the group's gradient to this L2 norm before the step; ``None`` leaves it."""


def _stored(tensor: Tensor) -> Tensor:
    """The tensor in its storage order: a weight matrix (out, in) as (in, out)."""
    return tensor.t() if tensor.dim() == 2 else tensor


def _view_as(segment: Tensor, parameter: Tensor) -> Tensor:
    """A view of a flat segment with the parameter's shape, matrices stored transposed."""
    if parameter.dim() == 2:
        rows, columns = parameter.shape
        return segment.view(columns, rows).t()
    return segment.view_as(parameter)


class FlatAdam:
    """Adam with per-group learning rate and gradient clip, one flat tensor per group."""

    def __init__(self, groups: Sequence[ParameterGroup], eps: float = 1e-8) -> None:
        parameters = [p for group in groups for p in group.parameters]
        if len({id(p) for p in parameters}) != len(parameters):
            msg = 'a parameter appears in more than one group'
            raise ValueError(msg)
        self.groups = list(groups)
        self.flat: list[Tensor] = []
        for group in groups:
            flat = torch.cat([_stored(p.detach()).flatten() for p in group.parameters]).requires_grad_()
            flat.grad = torch.zeros_like(flat)
            offset = 0
            for p in group.parameters:
                size = p.numel()
                p.data = _view_as(flat.data[offset : offset + size], p)
                # Autograd accumulates into an existing .grad in place: gradients land in flat.grad.
                p.grad = _view_as(flat.grad[offset : offset + size], p)
                offset += size
            self.flat.append(flat)
        self.optimizer = torch.optim.Adam(
            [
                {'params': [flat], 'lr': group.learning_rate}
                for flat, group in zip(self.flat, groups, strict=True)
            ],
            eps=eps,
            fused=True,
        )

    def steps_taken(self, group: int) -> int:
        """Adam steps the group has taken (restored with the optimiser's state)."""
        state = self.optimizer.state.get(self.flat[group], {})
        step = state.get('step')
        return 0 if step is None else int(step)

    def scale_learning_rate(self, group: int, factor: float) -> None:
        """Set the group's learning rate to ``factor`` times its configured one, for the next steps."""
        self.optimizer.param_groups[group]['lr'] = self.groups[group].learning_rate * factor

    def zero_grad(self) -> None:
        """Zero every gradient in place (the parameters keep their gradient views)."""
        for flat in self.flat:
            if flat.grad is not None:
                flat.grad.zero_()

    def step(self, skip: Sequence[int] = ()) -> None:
        """Clip each group's gradient norm, then take one Adam step (groups in ``skip`` stay put)."""
        for flat, group in zip(self.flat, self.groups, strict=True):
            if group.max_grad_norm is not None and flat.grad is not None:
                # clip_grad_norm_'s rule (scale by max / (norm + 1e-6) when below 1) on one tensor;
                # one norm and at most one multiply cost a fifth of its general form.
                coefficient = group.max_grad_norm / (float(torch.linalg.vector_norm(flat.grad)) + 1e-6)
                if coefficient < 1.0:
                    flat.grad.mul_(coefficient)
        if not skip:
            self.optimizer.step()
            return
        # A zero learning rate leaves those parameters where they are for this step.
        settings = self.optimizer.param_groups
        rates = [setting['lr'] for setting in settings]
        for index in skip:
            settings[index]['lr'] = 0.0
        try:
            self.optimizer.step()
        finally:
            for setting, rate in zip(settings, rates, strict=True):
                setting['lr'] = rate
