"""The ``liom`` command line: ``liom train``, ``benchmark``, ``curves``, ``train-opponents``, ``launch``."""

from __future__ import annotations

import os

# Acting multiplies 10-row matrices, where BLAS threads only add synchronisation: with the other
# core busy they made acting several times slower. This must be set before NumPy loads its BLAS;
# an explicit setting in the environment wins.
os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from liom_env_node import goal_bound
from liom_msgs_py.archive import ArchiveError
from liom_trainer import (
    analyse_runs,
    bag_recovery,
    benchmark,
    curves,
    evaluate_runs,
    export,
    fault_campaign,
    input_scale,
    launch,
    offline,
    opponent_training,
    paper_report,
    render,
    ros_benchmark,
    summary,
)
from liom_trainer.config import PRESETS, TrainConfig, field_help, step_count

__all__ = ['config_from_arguments', 'main', 'train_parser']

_SHORT_NAMES = {'total_steps': 'steps'}
"""Fields whose flag is shorter than the field name (``--steps`` for total_steps)."""


def _add_config_arguments(parser: argparse.ArgumentParser) -> None:
    # Options left out take the preset's value, so none has an argparse default of its own.
    for f in dataclasses.fields(TrainConfig):
        flag = '--' + _SHORT_NAMES.get(f.name, f.name).replace('_', '-')
        default = f.default
        kwargs: dict[str, Any] = {
            'dest': f.name,
            'help': f'{field_help(f.name)} (default preset: {default})',
            'default': argparse.SUPPRESS,
        }
        if f.name == 'preset':
            kwargs['choices'] = PRESETS
        if isinstance(default, bool):
            kwargs['action'] = argparse.BooleanOptionalAction
        elif isinstance(default, tuple):
            kwargs.update(nargs='*', type=int)
        elif f.name == 'total_steps':
            kwargs['type'] = step_count
        else:
            kwargs['type'] = type(default)
        parser.add_argument(flag, **kwargs)


def train_parser(parser: argparse.ArgumentParser) -> None:
    """Options of ``liom train``: one per :class:`TrainConfig` field, plus the outputs (not configuration)."""
    _add_config_arguments(parser)
    parser.add_argument(
        '--run-dir',
        type=Path,
        default=None,
        help='run directory (default: runs/<env>/<method>/seed<seed>); rerun on it to resume',
    )
    parser.add_argument(
        '--tensorboard',
        type=Path,
        default=None,
        metavar='DIR',
        help="also log evaluation.csv's figures and the last evaluation's embeddings for TensorBoard here",
    )
    parser.add_argument('--no-progress', action='store_true', help='no live progress line')


def config_from_arguments(arguments: argparse.Namespace) -> TrainConfig:
    """The :class:`TrainConfig` the parsed options describe: ``--preset``'s values, then each option given.

    Raises:
        ValueError: An option has a bad value.
    """
    given = {
        f.name: getattr(arguments, f.name)
        for f in dataclasses.fields(TrainConfig)
        if hasattr(arguments, f.name)
    }
    if 'opponent_ids' in given:
        given['opponent_ids'] = tuple(given['opponent_ids'])
    return TrainConfig.from_preset(given.pop('preset', 'default'), **given)


def _train(arguments: argparse.Namespace) -> int:
    from liom_trainer.training import train

    config = config_from_arguments(arguments)
    run_dir = (
        arguments.run_dir
        or Path('runs') / config.env.replace(':', '_') / config.method / f'seed{config.seed}'
    )
    train(
        config,
        run_dir,
        progress_stream=None if arguments.no_progress else sys.stderr,
        tensorboard=arguments.tensorboard,
    )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``liom``."""
    parser = argparse.ArgumentParser(
        prog='liom', description='LIOM on ROS 2: training and evaluation commands'
    )
    commands = parser.add_subparsers(dest='command', required=True)
    train_command = commands.add_parser('train', help='train an agent in-process on batched environments')
    train_parser(train_command)
    train_command.set_defaults(run=_train)
    benchmark.add_parser(commands)
    analyse_runs.add_parser(commands)
    curves.add_parser(commands)
    opponent_training.add_parser(commands)
    launch.add_parser(commands)
    offline.add_parser(commands)
    bag_recovery.add_parser(commands)
    fault_campaign.add_parser(commands)
    export.add_parser(commands)
    render.add_parser(commands)
    ros_benchmark.add_parser(commands)
    summary.add_parser(commands)
    paper_report.add_parser(commands)
    goal_bound.add_parser(commands)
    evaluate_runs.add_parser(commands)
    input_scale.add_parser(commands)
    arguments = parser.parse_args(argv)
    try:
        return int(arguments.run(arguments))
    except (ValueError, ArchiveError) as error:
        print(f'liom {arguments.command}: error: {error}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'liom {arguments.command}: interrupted; rerun the same command to resume', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
