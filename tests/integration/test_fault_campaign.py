"""The fault campaign (``liom faults``): each node of each profile killed mid-run, the network cut.

Each test runs one row of the campaign as ``liom faults`` does and asserts what README's table
states for it: the run recovered, lost no more than its bound, and left no unreadable bag.
"""

from __future__ import annotations

import pytest

from liom_trainer.fault_campaign import FAULTS, LOSSY_TRAIN_STEPS, Fault, run_fault
from liom_trainer.virtual_hosts import unavailable

pytestmark = [pytest.mark.ros, pytest.mark.faults]

KILLS = [f for f in FAULTS if f.target != 'network']
NETWORK = [f for f in FAULTS if f.target == 'network']


@pytest.mark.timeout(1200)
@pytest.mark.parametrize('fault', KILLS, ids=[f.name for f in KILLS])
def test_a_node_killed_mid_run_is_restarted_and_the_run_recovers_within_its_bound(fault: Fault, tmp_path):
    outcome = run_fault(fault, tmp_path)
    assert outcome.recovered, outcome
    assert outcome.lost <= outcome.bound, outcome
    assert outcome.unreadable_bags == 0, outcome
    assert outcome.recover_s is not None
    launch = (tmp_path / 'launch.out').read_text()
    assert (
        f'liom launch: {fault.target} was killed by SIGKILL; restarting it in 0.5 s (restart 1 of 1)'
        in launch
    )
    assert f'{fault.target}: exit 0 after 1 restart(s), {{' in launch
    if fault.target == 'env0':  # the other nodes told the new env from the old one
        assert outcome.figures['agent_saw_env_restarts'] == 1, outcome
        if fault.profile == 'train':
            assert outcome.figures['trainer_saw_env_restarts'] == 1, outcome


@pytest.mark.timeout(1200)
@pytest.mark.skipif(unavailable() is not None, reason=f'virtual hosts: {unavailable()}')
def test_a_partitioned_arena_host_rejoins_and_the_other_keeps_training(tmp_path):
    # The trainer on host 0, arena k on host k + 1; host 2 cut off for 10 s, then healed.
    outcome = run_fault(next(f for f in NETWORK if f.action.startswith('partition')), tmp_path)
    assert outcome.recovered, outcome
    assert outcome.figures['answers_while_cut'] == 0, outcome  # the cut was real
    assert outcome.recover_s is not None  # arena 1 trained from again after the heal
    assert outcome.lost <= outcome.bound, outcome


@pytest.mark.timeout(1200)
@pytest.mark.skipif(unavailable() is not None, reason=f'virtual hosts: {unavailable()}')
def test_an_arena_spread_over_two_hosts_plays_over_lossy_slow_links(tmp_path):
    outcome = run_fault(next(f for f in NETWORK if f.name == 'execute/lossy'), tmp_path)
    assert outcome.recovered, outcome
    # A loss repaired only after the env's 5 s fault path is a timeout: counted, and the run goes
    # on from the next tick; at most a tenth of the ticks.
    assert outcome.lost <= outcome.bound, outcome
    assert outcome.figures['round_trip_ms_p50'] >= 40, outcome  # the answers crossed the slow links
    assert outcome.figures['frames_dropped'] > 0, outcome


@pytest.mark.timeout(1200)
@pytest.mark.skipif(unavailable() is not None, reason=f'virtual hosts: {unavailable()}')
def test_online_training_over_lossy_slow_links_reaches_its_steps(tmp_path):
    # The trainer on one host, two arenas on two others, every link losing 5% and adding 20 ms:
    # the model updates (hundreds of DDS fragments each) get through the repairs.
    outcome = run_fault(next(f for f in NETWORK if f.name == 'train/lossy'), tmp_path)
    assert outcome.recovered, outcome
    assert outcome.figures['steps'] >= LOSSY_TRAIN_STEPS, outcome
    assert outcome.figures['frames_dropped'] > 0, outcome
    assert outcome.lost <= outcome.bound, outcome
