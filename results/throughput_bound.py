"""How close LIOM's training can come to the throughput targets: its matrix products alone.

Usage: python results/throughput_bound.py [ENV ...] [FIELD=INTEGER ...]
(default: the three built-in environments at the default preset; `vae_replay=0` overrides a
configuration field)

For each environment, in one process: trains LIOM as `liom benchmark` does (10 copies, one
thread) and times collect and update; then records every NumPy operation of one real collect and
update (the weight arrays and the acting record are swapped for views that log each ufunc call,
shapes included, and pass their type on to every array computed from them), and times, alone
and at the recorded shapes, (a) the matrix products and (b) the transcendental functions (tanh,
exp, log). Printed per 50 environment steps (one 5-step chunk of 10 copies). An implementation
that did nothing else would run at 50 / (a) steps/s; the target's budget per 50 steps is
50 / target.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any
from unittest.mock import patch

import numpy as np
from numpy.typing import NDArray

from liom_trainer import gradients as gradients_module
from liom_trainer import time_major
from liom_trainer.benchmark import TARGETS, measure_training, training_parts

SECONDS = 6.0
REPEATS = 200
TRANSCENDENTAL = ('tanh', 'exp', 'log')

Call = tuple[str, tuple[tuple[int, ...], ...]]


def recording_type(log: list[Call]) -> type[np.ndarray[Any, Any]]:
    """An ndarray subclass whose ufunc calls append (name, input shapes) to ``log``.

    Results are views of the same type, so every array computed from a weight is recorded too.
    """

    class Recorded(np.ndarray[Any, Any]):
        def __array_ufunc__(self, ufunc: np.ufunc, method: str, *inputs: Any, **kwargs: Any) -> Any:
            plain = [x.view(np.ndarray) if isinstance(x, Recorded) else x for x in inputs]
            if 'out' in kwargs:
                kwargs['out'] = tuple(
                    o.view(np.ndarray) if isinstance(o, Recorded) else o for o in kwargs['out']
                )
            if method == '__call__':
                log.append((ufunc.__name__, tuple(np.shape(x) for x in plain)))
            result = getattr(ufunc, method)(*plain, **kwargs)
            if isinstance(result, tuple):
                return tuple(r.view(Recorded) if isinstance(r, np.ndarray) else r for r in result)
            return result.view(Recorded) if isinstance(result, np.ndarray) else result

        def __array_function__(self, func: Any, types: Any, args: Any, kwargs: Any) -> Any:
            # np.concatenate, np.empty_like, ...: keep the type, so later products are recorded.
            result = func(*_plain(args), **_plain(kwargs))
            return result.view(Recorded) if isinstance(result, np.ndarray) else result

    return Recorded


def _plain(value: Any) -> Any:
    """``value`` with every ndarray subclass inside it (lists, tuples, dicts) viewed as ndarray."""
    if isinstance(value, np.ndarray):
        return value.view(np.ndarray)
    if isinstance(value, (list, tuple)) and not hasattr(value, '_fields'):
        return type(value)(_plain(item) for item in value)
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    return value


def _swap_arrays(owner: object, kind: type[np.ndarray[Any, Any]]) -> None:
    """Replace the float32 arrays among ``owner``'s attributes (and in its dicts, lists, tuples) by views."""

    def swapped(value: Any) -> Any:
        if isinstance(value, np.ndarray) and value.dtype == np.float32:
            return value.view(kind)
        if isinstance(value, dict):
            return {key: swapped(item) for key, item in value.items()}
        if isinstance(value, list):
            return [swapped(item) for item in value]
        if isinstance(value, tuple) and not hasattr(value, '_fields'):
            return tuple(swapped(item) for item in value)
        return value

    for name, value in vars(owner).items():
        setattr(owner, name, swapped(value))


def record_one_step(env: str, overrides: dict[str, Any]) -> list[Call]:
    """Every ufunc call of one collect and one update of LIOM on ``env``."""
    learner, collector = training_parts(env, 'liom', batched=True, overrides=overrides)
    log: list[Call] = []
    kind = recording_type(log)
    gradients = learner.hand_gradients
    if gradients is None:
        msg = 'the configuration is trained by autograd: there is no NumPy pass to record'
        raise ValueError(msg)
    owners: list[object] = [collector.actor.acting, gradients.acting, gradients]
    for net in (gradients.policy, gradients.observation_net, gradients.action_net):
        owners.extend(net.layers)
    owners.extend([gradients.hidden, gradients.gaussian])
    for owner in owners:
        _swap_arrays(owner, kind)
    # The acting record is stacked into new arrays: stack them as the recorded type too.
    stack = time_major.stack_steps

    def recorded_stack(parts: Any) -> Any:
        return stack(parts).view(kind)

    with patch.object(gradients_module, 'stack_steps', recorded_stack):
        learner.update(collector.collect())
    return log


def _matmul_flops(shapes: tuple[tuple[int, ...], ...]) -> int:
    a, b = shapes
    batch = int(np.prod(a[:-2])) if len(a) > 2 else 1
    rows = a[-2] if len(a) > 1 else 1
    columns = b[-1] if len(b) > 1 else 1
    return 2 * batch * rows * a[-1] * columns


def _best_seconds(run: Callable[[], None]) -> float:
    best = float('inf')
    for _ in range(5):
        began = time.perf_counter()
        for _ in range(REPEATS):
            run()
        best = min(best, (time.perf_counter() - began) / REPEATS)
    return best


def time_calls(calls: list[Call]) -> float:
    """Seconds to run ``calls`` once, each on contiguous float32 arrays of its shapes, into a buffer."""
    rng = np.random.default_rng(0)
    prepared: list[tuple[np.ufunc, list[NDArray[np.float32]], NDArray[np.float32]]] = []
    for name, shapes in calls:
        ufunc = getattr(np, name)
        # Positive inputs: log's domain, and exp's and tanh's cost does not depend on the sign.
        arrays = [(0.5 + rng.random(shape)).astype(np.float32) for shape in shapes]
        prepared.append((ufunc, arrays, ufunc(*arrays)))  # the result's buffer, reused as out

    def run() -> None:
        for ufunc, arrays, out in prepared:
            ufunc(*arrays, out=out)

    return _best_seconds(run)


def main() -> None:
    """Print, per environment, the measured speed and the time of its products and functions."""
    arguments = [a for a in sys.argv[1:] if '=' not in a]
    overrides: dict[str, Any] = {}
    for item in (a for a in sys.argv[1:] if '=' in a):
        key, value = item.split('=', 1)
        overrides[key] = int(value)
    envs = arguments or list(TARGETS)
    unknown = [env for env in envs if env not in TARGETS]
    if unknown:
        msg = f'no throughput target for {", ".join(unknown)}: choose from {", ".join(TARGETS)}'
        raise SystemExit(msg)
    print(f'# LIOM, 10 copies, one thread, overrides {overrides or "none"}; ms per 50 environment steps')
    print(
        '| environment | measured steps/s | collect + update ms | products | MFLOP | products alone ms |'
        ' tanh/exp/log alone ms | other ufunc calls | target budget ms | products / budget | bound steps/s |'
    )
    print('|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|')
    for env in envs:
        measured = measure_training(env, 'liom', batched=True, seconds=SECONDS, overrides=overrides)
        steps = measured.steps_per_second * (measured.collect_seconds + measured.update_seconds)
        per = 1e3 * 50 / steps
        log = record_one_step(env, overrides)
        products = [call for call in log if call[0] == 'matmul']
        functions = [call for call in log if call[0] in TRANSCENDENTAL]
        products_ms = 1e3 * time_calls(products)
        functions_ms = 1e3 * time_calls(functions)
        budget_ms = 1e3 * 50 / TARGETS[env]
        others = len(log) - len(products) - len(functions)
        print(
            f'| {measured.environment} | {measured.steps_per_second:,.0f} '
            f'| {measured.collect_seconds * per:.2f} + {measured.update_seconds * per:.2f} '
            f'| {len(products)} | {sum(_matmul_flops(s) for _, s in products) / 1e6:.0f} '
            f'| {products_ms:.2f} | {functions_ms:.2f} | {others} | {budget_ms:.2f} '
            f'| {products_ms / budget_ms:.0%} | {50e3 / products_ms:,.0f} |'
        )


if __name__ == '__main__':
    main()
