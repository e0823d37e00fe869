import signal
import subprocess
import sys

import numpy as np
import pytest
from tests.conftest import make_keys

from liom_agent_node.smoke_agent_node import linear_stand_in
from liom_msgs.msg import AgentAction, AgentObservation, ModelUpdate
from liom_msgs_py import (
    AgentObservationBatch,
    ModelWeights,
    decode_agent_action,
    encode_agent_observation,
    encode_model_update,
    topics,
)
from liom_trainer.processes import node_command
from liom_trainer.smoke import summary_line

pytestmark = pytest.mark.ros

ARENA = '/arena_0'
NS = ['-r', f'__ns:={ARENA}']


def test_smoke_job_passes_and_verifies_every_entry(ros_domain, tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            '-m',
            'liom_trainer.smoke',
            '--copies',
            '3',
            '--ticks',
            '60',
            '--timeout',
            '60',
            '--log-dir',
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'RESULT: PASS' in result.stdout
    assert 'entries joined and verified 180' in result.stdout
    assert 'mismatches 0' in result.stdout
    trainer = summary_line((tmp_path / 'trainer.log').read_text(), 'SMOKE_TRAINER')
    assert trainer is not None
    # Every stream topic was received: each message type crossed DDS.
    assert all(count > 0 for count in trainer['received'].values()), trainer['received']


def test_agent_node_reads_only_its_local_observation_and_the_model(nodes, probe):
    agent = nodes.start('agent', node_command('liom_agent_node', 'smoke_agent_node', NS))
    probe.spin_until(
        lambda: probe.has_node('smoke_agent_node', ARENA) or agent.returncode() is not None,
        timeout_s=30,
        what='the agent node in the graph',
    )
    probe.spin_until(
        lambda: len(probe.topics_of('smoke_agent_node', ARENA)[0]) >= 2,
        timeout_s=10,
        what='the agent subscriptions',
    )
    subscribed, published = probe.topics_of('smoke_agent_node', ARENA)
    assert subscribed == {f'{ARENA}/agent/observation', '/liom/model'}
    # It announces its answers only once it hears an env.
    assert not {f'{ARENA}/agent/action', f'{ARENA}/agent/embedding'} & published
    env_stand_in = probe.node.create_publisher(
        AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', topics.stream_qos()
    )
    try:
        probe.spin_until(
            lambda: f'{ARENA}/agent/action' in probe.topics_of('smoke_agent_node', ARENA)[1],
            timeout_s=10,
            what='the agent action publisher',
        )
        probe.spin_until(
            lambda: f'{ARENA}/agent/embedding' in probe.topics_of('smoke_agent_node', ARENA)[1],
            timeout_s=10,
            what='the agent embedding publisher',
        )
        subscribed, published = probe.topics_of('smoke_agent_node', ARENA)
        assert subscribed == {f'{ARENA}/agent/observation', '/liom/model'}
        assert not any('opponent' in topic for topic in subscribed | published)
    finally:
        probe.node.destroy_publisher(env_stand_in)


def _observation(n, obs, step, episode=0):
    return encode_agent_observation(
        AgentObservationBatch(
            arena=ARENA,
            keys=make_keys(n, episode=episode, step=step),
            observation=obs,
            reward=np.zeros(n, np.float32),
            terminated=np.zeros(n, bool),
            truncated=np.zeros(n, bool),
        ),
        0,
    )


def test_agent_node_survives_malformed_input_and_rejects_bad_models(nodes, probe):
    agent = nodes.start('agent', node_command('liom_agent_node', 'smoke_agent_node', NS))
    obs_pub = probe.node.create_publisher(
        AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', topics.stream_qos()
    )
    model_pub = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
    actions: list[AgentAction] = []
    action_sub = probe.node.create_subscription(
        AgentAction, f'{ARENA}/{topics.AGENT_ACTION}', actions.append, topics.stream_qos()
    )
    try:
        probe.spin_until(
            lambda: (
                obs_pub.get_subscription_count() >= 1
                and action_sub.get_publisher_count() >= 1
                and model_pub.get_subscription_count() >= 1
            ),
            timeout_s=30,
            what='the agent endpoints',
        )
        rng = np.random.default_rng(5)
        good = ModelWeights(
            1,
            'smoke',
            'linear',
            {},
            {
                'policy': rng.normal(size=(5, 13)).astype(np.float32),
                'encoder': rng.normal(size=(3, 13)).astype(np.float32),
            },
        )
        corrupt = encode_model_update(good, 0)
        corrupt.checksum = '0' * 64
        model_pub.publish(corrupt)
        # /liom/model keeps one sample: wait for each rejection before publishing the next update.
        probe.spin_until(
            lambda: agent.output().count('rejected model update') >= 1,
            timeout_s=10,
            what='the corrupt update to be rejected',
        )
        wrong_shape = encode_model_update(
            ModelWeights(
                2,
                'smoke',
                'linear',
                {},
                {'policy': np.zeros((4, 13), np.float32), 'encoder': np.zeros((3, 13), np.float32)},
            ),
            0,
        )
        model_pub.publish(wrong_shape)
        probe.spin_until(
            lambda: agent.output().count('rejected model update') >= 2,
            timeout_s=10,
            what='the mis-shaped update to be rejected',
        )

        nan_obs = _observation(2, np.zeros((2, 13), np.float32), step=0)
        nan_obs.observation[5] = float('nan')
        obs_pub.publish(nan_obs)
        obs_pub.publish(_observation(2, np.zeros((2, 7), np.float32), step=0))  # wrong width
        observation = rng.normal(size=(2, 13)).astype(np.float32)
        obs_pub.publish(_observation(2, observation, step=1))
        probe.spin_until(lambda: len(actions) >= 1, timeout_s=10, what='an action for the valid observation')
        first = decode_agent_action(actions[0])
        assert first.model_version == 0, 'a corrupt or mis-shaped update must not be applied'
        assert first.keys.step.tolist() == [1, 1]

        model_pub.publish(encode_model_update(good, 0))
        # A transient-local depth-1 topic: the agent sees the good update; wait until it answers with it.
        step = 2
        while True:
            answered = len(actions)
            obs_pub.publish(_observation(2, observation, step=step))
            probe.spin_until(
                lambda n=answered: len(actions) > n, timeout_s=10, what=f'an action for step {step}'
            )
            latest = decode_agent_action(actions[-1])
            if latest.model_version == 1:
                break
            step += 1
            assert step < 50, 'the good model update was never applied'
        expected_action, _ = linear_stand_in(good, observation)
        np.testing.assert_array_equal(latest.action, expected_action)
        assert agent.returncode() is None
    finally:
        probe.node.destroy_publisher(obs_pub)
        probe.node.destroy_publisher(model_pub)
        probe.node.destroy_subscription(action_sub)
    codes = nodes.stop()
    assert codes['agent'] == 0
    summary = summary_line(agent.output(), 'SMOKE_AGENT')
    assert summary is not None
    assert summary['dropped'] == {'malformed': 1, 'wrong observation size': 1}
    assert len(summary['rejected_models']) == 2
    assert 'checksum' in summary['rejected_models'][0]
    assert 'shapes' in summary['rejected_models'][1]


def test_sigterm_stops_every_node_cleanly(nodes, probe):
    nodes.start(
        'trainer',
        node_command('liom_trainer', 'smoke_trainer_node', [*NS, '-p', 'expected_entries:=100000000']),
    )
    nodes.start('agent', node_command('liom_agent_node', 'smoke_agent_node', NS))
    nodes.start(
        'env',
        node_command(
            'liom_env_node', 'smoke_env_node', [*NS, '-p', 'ticks:=100000000', '-p', 'wait_for_trainer:=true']
        ),
    )
    answers: list[AgentAction] = []
    watcher = probe.node.create_subscription(
        AgentAction, f'{ARENA}/{topics.AGENT_ACTION}', answers.append, topics.stream_qos()
    )
    probe.spin_until(
        lambda: bool(answers) or bool(set(nodes.processes) - set(nodes.running())),
        timeout_s=30,
        what='the agent to answer a tick',
    )
    probe.node.destroy_subscription(watcher)
    assert nodes.running() == ['trainer', 'agent', 'env']
    for name in nodes.processes:
        nodes.signal(name, signal.SIGTERM)
    codes = nodes.wait(timeout_s=10)
    # Exit codes, not SIGKILL: every node handled SIGTERM itself within the grace period.
    assert codes == {'trainer': 0, 'agent': 0, 'env': 0}, {
        n: p.output()[-2000:] for n, p in nodes.processes.items()
    }
    agent_summary = summary_line(nodes.processes['agent'].output(), 'SMOKE_AGENT')
    assert agent_summary is not None
    assert agent_summary['ticks_answered'] > 0


@pytest.mark.parametrize(
    ('package', 'executable', 'params', 'named'),
    [
        ('liom_env_node', 'smoke_env_node', ['copies:=0'], "'copies' must be an integer >= 1"),
        ('liom_env_node', 'smoke_env_node', ['copies:=abc'], 'copies'),
        ('liom_env_node', 'smoke_env_node', ['action_timeout_s:=-1.0'], "'action_timeout_s' must be > 0"),
        ('liom_agent_node', 'smoke_agent_node', ['n_actions:=0'], "'n_actions' must be >= 1"),
        ('liom_trainer', 'smoke_trainer_node', ['expected_entries:=0'], 'expected_entries must be >= 1'),
    ],
)
def test_bad_configuration_stops_the_node_naming_the_parameter(
    ros_domain, package, executable, params, named
):
    ros_args = [arg for p in params for arg in ('-p', p)]
    result = subprocess.run(
        node_command(package, executable, ros_args), capture_output=True, text=True, timeout=60, check=False
    )
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'bad configuration' in result.stdout
    assert named in result.stdout
