"""The environment benchmark command runs and reports what it measured (no speed is asserted here)."""

from __future__ import annotations

import re

from liom_env_node.benchmark import main

ROW = re.compile(r'^\| (\w+) \| (\d+) \| ([\d,]+) \| ([\d,]+|-) \| ([\d.]+x|-) \|$', re.MULTILINE)


def test_benchmark_prints_one_row_per_environment_and_copy_count(capsys):
    example = 'liom_env_node.example_environment:signal_game'
    code = main(
        ['--env', 'speaker_listener', example, '--copies', '1', '3', '--seconds', '0.05', '--target', '0']
    )
    out = capsys.readouterr().out
    rows = ROW.findall(out)
    assert [(name, int(copies)) for name, copies, *_ in rows] == [
        ('speaker_listener', 1),
        ('speaker_listener', 3),
        ('signal_game', 1),
        ('signal_game', 3),
    ]
    for name, _, pettingzoo, batched, ratio in rows:
        if name == 'signal_game':  # no batched implementation: nothing to compare
            assert (batched, ratio) == ('-', '-')
            continue
        measured = float(batched.replace(',', '')) / float(pettingzoo.replace(',', ''))
        assert abs(measured - float(ratio.rstrip('x'))) <= 0.05 + 0.01 * measured
    assert code == 0
    assert 'target met' in out


def test_benchmark_exits_1_and_names_what_missed_the_target(capsys):
    code = main(['--env', 'speaker_listener', '--copies', '1', '--seconds', '0.05', '--target', '1000000'])
    out = capsys.readouterr().out
    assert code == 1
    assert 'below target: speaker_listener at 1 copies' in out
