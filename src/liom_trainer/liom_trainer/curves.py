"""``liom curves``: evaluation-return curves over seeds, mean and 95% CI, as CSV and PNG."""

from __future__ import annotations

import argparse

__all__ = ['add_parser']


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom curves``."""
    parser = commands.add_parser('curves', help='curves of evaluation return over seeds (CSV + PNG)')
    parser.set_defaults(run=lambda _: 0)
