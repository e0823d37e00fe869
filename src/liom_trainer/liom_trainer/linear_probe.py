"""A linear probe: how well a label can be read off embeddings by a linear map, on held-out rows.

A picture of embeddings cannot fail; this number can. The probe is a multinomial logistic
regression on standardised features, fitted to part of the rows and scored on the rest. A score
near :attr:`ProbeScore.chance` says the embeddings do not carry the label linearly; near 1 says
they do.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

__all__ = ['ProbeScore', 'linear_probe']


@dataclass(frozen=True)
class ProbeScore:
    """A probe's accuracy on the held-out rows, and what guessing would score there."""

    accuracy: float
    """Share of held-out rows whose label the probe predicts."""
    chance: float
    """Share of held-out rows in their most common label: the most any constant guess scores there."""
    classes: int
    """Distinct labels among all rows."""
    held_out: int
    """Rows scored."""


def linear_probe(
    features: NDArray[np.floating],
    labels: NDArray[np.integer],
    seed: int = 0,
    held_out: float = 0.3,
    l2: float = 1e-3,
) -> ProbeScore:
    """Fit a linear classifier of ``labels`` from ``features`` and score it on held-out rows.

    The rows are split at random (``seed``) so that ``held_out`` of them are scored and the rest
    fitted. Features are standardised with the fitted rows' mean and deviation; the classifier
    minimises cross-entropy plus ``l2`` times the squared weights (L-BFGS, to convergence).

    Raises:
        ValueError: The shapes disagree, fewer than two labels occur, or a split would be empty.
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(labels)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        msg = f'a probe needs (rows, width) features and one label per row, got {x.shape} and {y.shape}'
        raise ValueError(msg)
    values, y = np.unique(y, return_inverse=True)
    if len(values) < 2:
        msg = f'a probe needs at least two distinct labels, got {values.tolist()}'
        raise ValueError(msg)
    scored = round(held_out * len(y))
    if not 0 < scored < len(y):
        msg = f'held_out={held_out} of {len(y)} rows leaves an empty split'
        raise ValueError(msg)
    order = np.random.default_rng(seed).permutation(len(y))
    test, train = order[:scored], order[scored:]
    mean, deviation = x[train].mean(axis=0), x[train].std(axis=0)
    deviation[deviation == 0] = 1.0
    standard = torch.from_numpy((x - mean) / deviation)
    target = torch.from_numpy(y.astype(np.int64))
    weight = torch.zeros((x.shape[1], len(values)), dtype=torch.float64, requires_grad=True)
    bias = torch.zeros(len(values), dtype=torch.float64, requires_grad=True)
    optimiser = torch.optim.LBFGS([weight, bias], max_iter=500, line_search_fn='strong_wolfe')
    fitted = torch.from_numpy(train)

    def objective() -> torch.Tensor:
        optimiser.zero_grad()
        logits = standard[fitted] @ weight + bias
        loss = torch.nn.functional.cross_entropy(logits, target[fitted]) + l2 * (weight**2).sum()
        loss.backward()
        return loss

    optimiser.step(objective)  # type: ignore[no-untyped-call]
    with torch.no_grad():
        predicted = (standard[torch.from_numpy(test)] @ weight + bias).argmax(dim=1).numpy()
    return ProbeScore(
        accuracy=float((predicted == y[test]).mean()),
        chance=float(np.bincount(y[test]).max() / scored),
        classes=len(values),
        held_out=scored,
    )
