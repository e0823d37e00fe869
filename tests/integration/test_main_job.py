"""The main job end to end on a small budget: training, execution over ROS, the bag."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from liom_trainer.bags import message_counts

pytestmark = pytest.mark.ros


ROOT = Path(__file__).resolve().parents[2]


def test_the_main_job_trains_executes_over_ros_and_records(ros_domain, tmp_path):
    # README's first command as written, on a small budget (the docs test relies on this one).
    done = subprocess.run(
        [
            'bash',
            str(ROOT / 'scripts/main.sh'),
            '--steps',
            '5000',
            '--episodes',
            '20',
            '--runs',
            str(tmp_path / 'runs'),
            '--bags',
            str(tmp_path / 'bags'),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert 'RESULT: PASS' in done.stdout
    for method in ('liom', 'nom'):  # every evaluation is shown while the agents train
        assert f'  {method}: step 0 of 5,000, evaluation return ' in done.stdout
    rows = [line for line in done.stdout.splitlines() if line.startswith(('| liom |', '| nom |'))]
    assert len(rows) == 2, done.stdout
    for row in rows:
        episodes, _, timeouts, dropped = (cell.strip() for cell in row.strip('|').split('|')[1:])
        assert int(episodes) >= 20
        assert (timeouts, dropped) == ('0', '0')
    (bag,) = (tmp_path / 'bags').iterdir()
    counts = message_counts(bag)
    for arena in ('/arena_liom', '/arena_nom'):
        assert counts[f'{arena}/agent/observation'] > 0
        # Complete from the first tick: the env's writers keep it for a recorder whose side of
        # the match completes late (it once missed the first tick's opponent messages so).
        assert counts[f'{arena}/agent/action'] == counts[f'{arena}/opponent/observation']
    assert counts['/arena_liom/agent/embedding'] == counts['/arena_liom/agent/action']
    assert counts['/arena_nom/agent/embedding'] == 0  # NOM has no opponent model
