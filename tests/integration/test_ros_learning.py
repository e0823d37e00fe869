"""Online training over ROS learns: the train profile's LIOM agent beats the untrained one over ROS.

``liom launch train`` (env, agent and trainer node over DDS; exact on-policy pacing: the agent
waits for the update learned from each chunk, so the run does not depend on timing) trains LIOM on
speaker-listener for a fixed seed and budget; then the execute profile plays the untrained and the
trained agent, 300 episodes each on the same seed, against all ten speakers. Returns are sums of
-squared distance over 25 steps: about -40 untrained. The budget is inside the jump the first
seeds make between 75k and 125k steps (to about -16 in-process, results/paper_budget): at 100k
this run's trained agent returned -24.7 against -44.1 untrained, 19.4 apart (at 150k, its
trainer logged -15.9 over its last 100 training episodes).

The time limits are hang guards only, several times what the run takes on a loaded 2-core machine
(250k steps took 600 s there beside the rest of the suite and two trainings).
"""

from __future__ import annotations

import pytest
from tests.launching import run_launch

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STEPS = 100_000
MARGIN = 5.0
"""Return the trained agent must beat the untrained one by."""


def _return_over_ros(checkpoint: str, log_dir) -> float:
    argv = ['execute', '--checkpoint', checkpoint, '--episodes', '300', '--seed', '1000']
    env = run_launch(argv, log_dir, timeout_s=300)['env0']['summary']
    assert env['episodes'] >= 300
    assert env['timeouts'] == 0
    return float(env['return_mean'])


@pytest.mark.timeout(2400)
def test_online_training_over_ros_improves_the_evaluation_return(ros_domain, tmp_path):
    run = tmp_path / 'run'
    argv = ['train', '--seed', '0', '--steps', str(STEPS), '--run-dir', str(run)]
    processes = run_launch(argv, tmp_path / 'train-logs', timeout_s=1500)
    trainer = processes['trainer']['summary']
    assert trainer['steps'] >= STEPS
    assert trainer['policy_lag_max'] == 0  # every chunk learned by the model that collected it
    assert processes['agent0']['summary']['unpaced_ticks'] == 0
    untrained = _return_over_ros(str(run / 'initial_agent.npz'), tmp_path / 'untrained')
    trained = _return_over_ros(str(run / 'agent.npz'), tmp_path / 'trained')
    assert trained > untrained + MARGIN, {'untrained': untrained, 'trained': trained}
