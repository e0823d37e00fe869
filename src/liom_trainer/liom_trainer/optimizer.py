"""Parameter groups packed into flat buffers, optimised by torch's fused Adam kernel.

The networks here are small (about 160k weights in ~30 tensors), and torch's Adam spends most of
an update on per-tensor bookkeeping. Each group's parameters (and gradients) are therefore moved
into views of one flat tensor per group; the optimiser, the clipping and the zeroing then see one
tensor per group. Arithmetic stays torch's own: the kernel ``torch.optim.Adam(fused=True)`` runs,
``torch._fused_adam_``, called the way that optimiser calls it (tested equal bit for bit), and
``clip_grad_norm_``'s rule applied to the one tensor. The kernel is called directly because every
method of ``torch.optim.Optimizer`` first imports TorchDynamo, the compiler, which no update here
uses: ``import torch`` took 3.9 s of CPU on the development machine, with ``torch._dynamo``
6.7-7.0 s, and a 500-step ``liom train`` 2 s less without it (src/liom_trainer/README.md, "Speed").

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

__all__ = ['AdamState', 'FlatAdam', 'ParameterGroup']


@dataclass(frozen=True)
class ParameterGroup:
    """Parameters that share a learning rate, a gradient-norm clip and a first-moment decay."""

    parameters: Sequence[nn.Parameter]
    learning_rate: float
    max_grad_norm: float | None = None
    """Clip the group's gradient to this L2 norm before the step; ``None`` leaves it."""
    beta1: float = 0.9
    """Adam's decay of the gradient's running mean (torch's default); beta2 is torch's 0.999."""


def _stored(tensor: Tensor) -> Tensor:
    """The tensor in its storage order: a weight matrix (out, in) as (in, out)."""
    return tensor.t() if tensor.dim() == 2 else tensor


def _view_as(segment: Tensor, parameter: Tensor) -> Tensor:
    """A view of a flat segment with the parameter's shape, matrices stored transposed."""
    if parameter.dim() == 2:
        rows, columns = parameter.shape
        return segment.view(columns, rows).t()
    return segment.view_as(parameter)


@dataclass(frozen=True)
class AdamState:
    """One group's Adam state, as ``torch.optim.Adam(fused=True)`` keeps it."""

    step: Tensor
    """Steps taken, a float32 scalar tensor (the fused kernel reads it)."""
    exp_avg: Tensor
    """First-moment estimate, the group's flat shape."""
    exp_avg_sq: Tensor
    """Second-moment estimate, the group's flat shape."""


BETA2 = 0.999
"""torch's Adam default, which the paper's Appendix D leaves as it is (beta1: per group)."""


class FlatAdam:
    """Adam with per-group learning rate, gradient clip and beta1, one flat tensor per group."""

    def __init__(self, groups: Sequence[ParameterGroup], eps: float = 1e-8) -> None:
        parameters = [p for group in groups for p in group.parameters]
        if len({id(p) for p in parameters}) != len(parameters):
            msg = 'a parameter appears in more than one group'
            raise ValueError(msg)
        self.groups = list(groups)
        self.eps = eps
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
        self.learning_rates = [group.learning_rate for group in groups]
        """Each group's learning rate for the next step."""
        self.state: list[AdamState | None] = [None] * len(groups)
        """Each group's state; ``None`` until its first step, as torch's Adam creates it lazily."""

    def steps_taken(self, group: int) -> int:
        """Adam steps the group has taken (restored with the optimiser's state)."""
        state = self.state[group]
        return 0 if state is None else int(state.step)

    def scale_learning_rate(self, group: int, factor: float) -> None:
        """Set the group's learning rate to ``factor`` times its configured one, for the next steps."""
        self.learning_rates[group] = self.groups[group].learning_rate * factor

    def load_state(self, group: int, state: AdamState) -> None:
        """Take ``state`` (a checkpoint's) as the group's.

        Raises:
            ValueError: A moment's shape is not the group's.
        """
        expected = tuple(self.flat[group].shape)
        for key in ('exp_avg', 'exp_avg_sq'):
            shape = tuple(getattr(state, key).shape)
            if shape != expected:
                msg = f'optimiser {key} of group {group} has shape {shape}, this learner needs {expected}'
                raise ValueError(msg)
        self.state[group] = AdamState(
            state.step.to(torch.float32).reshape(()).clone(), state.exp_avg.clone(), state.exp_avg_sq.clone()
        )

    def zero_grad(self) -> None:
        """Zero every gradient in place (the parameters keep their gradient views)."""
        for flat in self.flat:
            if flat.grad is not None:
                flat.grad.zero_()

    def clip_gradients(self) -> None:
        """Scale each clipped group's gradient to at most its ``max_grad_norm`` (L2)."""
        for flat, group in zip(self.flat, self.groups, strict=True):
            if group.max_grad_norm is not None and flat.grad is not None:
                # clip_grad_norm_'s rule (scale by max / (norm + 1e-6) when below 1) on one tensor;
                # one norm and at most one multiply cost a fifth of its general form.
                coefficient = group.max_grad_norm / (float(torch.linalg.vector_norm(flat.grad)) + 1e-6)
                if coefficient < 1.0:
                    flat.grad.mul_(coefficient)

    def step(self, skip: Sequence[int] = ()) -> None:
        """Clip each group's gradient norm, then take one Adam step (groups in ``skip`` stay put).

        A skipped group still takes the step at a learning rate of zero: its moments and its step
        count move on, as they did when this was ``torch.optim.Adam`` with the rate set to zero.
        """
        self.clip_gradients()
        with torch.no_grad():
            for index, flat in enumerate(self.flat):
                if flat.grad is None:
                    continue
                state = self.state[index]
                if state is None:
                    state = AdamState(
                        torch.zeros((), dtype=torch.float32), torch.zeros_like(flat), torch.zeros_like(flat)
                    )
                    self.state[index] = state
                state.step.add_(1)
                torch._fused_adam_(
                    [flat],
                    [flat.grad],
                    [state.exp_avg],
                    [state.exp_avg_sq],
                    [],
                    [state.step],
                    amsgrad=False,
                    lr=0.0 if index in skip else self.learning_rates[index],
                    beta1=self.groups[index].beta1,
                    beta2=BETA2,
                    weight_decay=0.0,
                    eps=self.eps,
                    maximize=False,
                    grad_scale=None,
                    found_inf=None,
                )
