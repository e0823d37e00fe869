"""The env node and the agent node as real processes over DDS (issue: the ROS graph)."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from tests.launching import run_launch
from tests.model_configs import liom_config
from tests.recording import checkpoint, start_recorded_arena

from liom_agent_node.agent_model import AgentModel, save_execution_checkpoint
from liom_agent_node.local_agent import model_update
from liom_msgs.msg import AgentAction, AgentObservation, ModelUpdate
from liom_msgs_py import (
    AgentActionBatch,
    AgentObservationBatch,
    StepKeys,
    decode_agent_action,
    decode_agent_observation,
    encode_agent_action,
    encode_agent_observation,
    encode_model_update,
    topics,
)
from liom_trainer.processes import node_command, ros_arguments, summary_line
from liom_trainer.run_lock import RunDirectoryLock

pytestmark = pytest.mark.ros

ARENA = '/arena_0'
# The env node that must be in the graph before a second starts runs under this name: an env node
# that an earlier test SIGKILLed stays listed as 'env_node' until its DDS lease ends, and waiting
# on that stale entry let the second node join first.
FIRST_ENV = 'first_env_node'


def ros_args(**parameters: object) -> list[str]:
    return ros_arguments(ARENA, parameters)


def published_by(probe, node: str) -> set[str]:
    """Topics ``node`` of the arena publishes, empty while the graph does not know it fully yet."""
    try:
        published: set[str] = probe.topics_of(node, ARENA)[1]
        return published
    except _rclpy.NodeNameNonExistentError:
        return set()


@pytest.fixture
def subscribe(probe):
    """Subscribe the probe for one test; the subscriptions are removed when it ends."""
    made = []

    def create(message_type, topic, qos):
        received: list[Any] = []
        made.append(probe.node.create_subscription(message_type, topic, received.append, qos))
        return received

    yield create
    for subscription in made:
        probe.node.destroy_subscription(subscription)


@pytest.fixture
def publish(probe):
    """Publishers of the probe for one test (a transient-local sample must not outlive its test)."""
    made = []

    def create(message_type, topic, qos):
        made.append(probe.node.create_publisher(message_type, topic, qos))
        return made[-1]

    yield create
    for publisher in made:
        probe.node.destroy_publisher(publisher)


def run_pair(nodes, probe, tmp_path: Path, name: str, **env_parameters: object) -> dict[str, Any]:
    """Run env + agent until the env has finished its episodes; return the env's summary."""
    agent = nodes.start(
        f'agent-{name}',
        node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=checkpoint(tmp_path), seed=3)),
    )
    env = nodes.start(f'env-{name}', node_command('liom_env_node', 'env_node', ros_args(**env_parameters)))
    probe.spin_until(lambda: probe.has_node('agent_node', ARENA), 30, 'the agent node')
    probe.spin_until(lambda: env.returncode() is not None, 120, 'the env node to finish its episodes')
    assert env.returncode() == 0, env.output()
    summary = summary_line(env.output(), 'LIOM_ENV')
    assert summary is not None, env.output()
    subscribed, published = probe.topics_of('agent_node', ARENA)
    nodes.stop([agent.name])
    return {
        'summary': summary,
        'agent_subscribed': subscribed,
        'agent_published': published,
        'env_output': env.output(),
    }


def test_execution_uses_local_topics_only_and_privileged_topics_change_nothing(nodes, probe, tmp_path):
    # action_timeout_s as an integer: ROS parses '2' as one, and a number parameter takes it.
    common = {
        'copies': 3,
        'seed': 4,
        'episodes': 30,
        'environment': 'speaker_listener',
        'action_timeout_s': 2,
    }
    on = run_pair(nodes, probe, tmp_path, 'on', publish_privileged=True, **common)
    # env/spec says what the arena runs (environment and sizes), nothing about the opponent.
    assert on['agent_subscribed'] == {
        f'{ARENA}/agent/observation',
        f'{ARENA}/{topics.ARENA_SPEC}',
        topics.MODEL,
    }
    assert on['agent_published'] >= {f'{ARENA}/agent/action', f'{ARENA}/agent/embedding'}
    assert not any('opponent' in topic for topic in on['agent_subscribed'] | on['agent_published'])
    off = run_pair(nodes, probe, tmp_path, 'off', publish_privileged=False, **common)
    assert on['summary']['episodes'] == off['summary']['episodes'] == 30
    assert on['summary']['return_by_opponent'] == off['summary']['return_by_opponent']
    assert on['summary']['timeouts'] == off['summary']['timeouts'] == 0


def test_an_env_node_with_the_held_out_opponents_plays_them_on_the_same_episodes(nodes, probe, tmp_path):
    common = {'copies': 3, 'seed': 4, 'episodes': 30, 'environment': 'speaker_listener'}
    seen = run_pair(nodes, probe, tmp_path, 'seen', **common)
    held_out = run_pair(nodes, probe, tmp_path, 'held-out', opponent_set='held_out', **common)
    assert 'speaker_listener: 3 copies, held-out opponents [0, 1, 2' in held_out['env_output']
    assert 'held-out' not in seen['env_output']
    assert seen['summary']['episodes'] == held_out['summary']['episodes'] == 30
    # The same opponent ids are drawn; other speakers send other messages, so the agent moves
    # otherwise and the returns differ.
    assert seen['summary']['return_by_opponent'].keys() == held_out['summary']['return_by_opponent'].keys()
    assert seen['summary']['return_by_opponent'] != held_out['summary']['return_by_opponent']


def test_without_privileged_topics_the_env_publishes_none(nodes, probe, tmp_path):
    env = nodes.start(
        'env', node_command('liom_env_node', 'env_node', ros_args(copies=2, publish_privileged=False))
    )
    probe.spin_until(
        lambda: f'{ARENA}/agent/observation' in published_by(probe, 'env_node'),
        30,
        "the env node's topics",
    )
    time.sleep(0.5)  # every publisher is created in the constructor: give the graph time to show them all
    published = published_by(probe, 'env_node')
    assert f'{ARENA}/agent/observation' in published
    assert not any('opponent' in topic for topic in published)
    nodes.stop([env.name])


def test_a_killed_agent_truncates_the_episode_and_a_restarted_one_continues_with_the_latest_model(
    nodes, probe, subscribe, publish, tmp_path
):
    observations = subscribe(AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    answers = subscribe(AgentAction, f'{ARENA}/{topics.AGENT_ACTION}', topics.answer_qos())

    def seen(start: int = 0) -> list[AgentObservationBatch]:
        return [decode_agent_observation(m) for m in observations[start:]]

    model_pub = publish(ModelUpdate, topics.MODEL, topics.model_qos())
    path = checkpoint(tmp_path)
    env = nodes.start(
        'env', node_command('liom_env_node', 'env_node', ros_args(copies=2, action_timeout_s=0.5))
    )
    first = nodes.start('agent-1', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=path)))
    probe.spin_until(
        lambda: any(int(b.keys.step.max()) >= 10 for b in seen()), 60, 'ten steps of the first episode'
    )
    nodes.signal(first.name, signal.SIGKILL)
    nodes.wait([first.name], timeout_s=10)
    killed_at = len(observations)
    probe.spin_until(
        lambda: any(b.truncated.all() and int(b.keys.step.min()) < 25 for b in seen(killed_at)),
        30,
        'the env node to truncate the episode it was waiting in',
    )
    assert env.returncode() is None  # still running, holding the next tick
    truncated = next(b for b in seen(killed_at) if b.truncated.all())
    # A newer model arrives while no agent runs; the restarted agent must pick it up.
    model_pub.publish(encode_model_update(model_update(AgentModel(liom_config()), version=7), 0))
    restarted_at = len(observations)
    nodes.start('agent-2', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=path)))
    probe.spin_until(
        lambda: any(decode_agent_action(m).model_version == 7 for m in answers),
        60,
        'actions of the restarted agent with model 7',
    )
    later = seen(restarted_at)
    assert later, 'no ticks after the restart'
    assert int(later[-1].keys.episode.min()) > int(truncated.keys.episode.max())
    assert env.returncode() is None, env.output()
    nodes.stop([env.name])
    summary = summary_line(env.output(), 'LIOM_ENV')
    assert summary is not None, env.output()
    # One tick given up, then held until the new agent appeared: no episodes cut at their first step.
    assert summary['timeouts'] + summary['agents_lost'] == 1, summary


def _publish_tick(publisher, arena: str, observation_dim: int, step: int) -> None:
    """One tick of one copy (episode 0, zero observation), stamped now: not replayed history."""
    keys = StepKeys(
        copy=np.zeros(1, np.uint32), episode=np.zeros(1, np.uint64), step=np.full(1, step, np.uint32)
    )
    publisher.publish(
        encode_agent_observation(
            AgentObservationBatch(
                arena=arena,
                keys=keys,
                observation=np.zeros((1, observation_dim), np.float32),
                reward=np.zeros(1, np.float32),
                terminated=np.zeros(1, np.bool_),
                truncated=np.zeros(1, np.bool_),
            ),
            time.time_ns(),
        )
    )


def test_a_paced_agent_holds_for_a_slow_trainer_and_for_a_gone_one_until_a_trainer_is_back(
    nodes, probe, publish, tmp_path
):
    # An arena of its own: a killed agent of an earlier test stays on the graph until its lease ends.
    arena = '/arena_paced'
    config = liom_config()
    answers: list[AgentAction] = []
    answer_sub = probe.node.create_subscription(
        AgentAction, f'{arena}/{topics.AGENT_ACTION}', answers.append, topics.answer_qos()
    )
    observation_pub = publish(AgentObservation, f'{arena}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    trainer = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
    trainer.publish(encode_model_update(model_update(AgentModel(config), version=1), 0))
    agent = nodes.start(
        'agent',
        node_command(
            'liom_agent_node',
            'agent_node',
            ros_arguments(arena, {'checkpoint': checkpoint(tmp_path), 'ticks_ahead': 2}),
        ),
    )
    probe.spin_until(
        lambda: observation_pub.get_subscription_count() >= 1 and answer_sub.get_publisher_count() >= 1,
        30,
        'the agent to subscribe and publish',
    )

    def tick(step: int) -> None:
        _publish_tick(observation_pub, arena, config.observation_dim, step)

    for step in (0, 1):  # within ticks_ahead: answered (after the trainer's first model)
        tick(step)
        probe.spin_until(lambda n=step + 1: len(answers) >= n, 60, f'the answer to tick {step}')
    tick(2)  # beyond: held until an update reports learning from the arena
    # Well past the wall-clock limit the hold used to have (1 s): a slow trainer is waited for.
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline:
        probe.executor.spin_once(timeout_sec=0.05)
    assert len(answers) == 2, [decode_agent_action(m).keys.step.tolist() for m in answers]
    probe.node.destroy_publisher(trainer)  # the trainer leaves: nothing would learn from an answer
    probe.spin_until(lambda: 'the trainer has left the graph' in agent.output(), 60, 'the agent to see it')
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        probe.executor.spin_once(timeout_sec=0.05)
    assert len(answers) == 2
    # A restarted trainer: it resumes from its checkpoint, the weights the agent has.
    trainer = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
    probe.spin_until(lambda: len(answers) >= 3, 60, 'the held tick answered once a trainer is back')
    probe.node.destroy_publisher(trainer)
    assert decode_agent_action(answers[2]).keys.step.tolist() == [2]
    probe.node.destroy_subscription(answer_sub)
    nodes.stop([agent.name])
    summary = summary_line(agent.output(), 'LIOM_AGENT')
    assert summary is not None, agent.output()
    assert (summary['released_by_new_trainer'], summary['unpaced_ticks']) == (1, 0), summary
    assert summary['model_version'] == 1


def test_a_trainer_restarted_before_the_old_one_left_the_graph_releases_the_hold(
    nodes, probe, publish, tmp_path
):
    # A trainer killed with SIGKILL stays matched until its DDS lease ends, and its replacement
    # may publish before that: the new trainer is told by the id in the update's header.
    arena = '/arena_retrained'
    config = liom_config()
    answers: list[AgentAction] = []
    answer_sub = probe.node.create_subscription(
        AgentAction, f'{arena}/{topics.AGENT_ACTION}', answers.append, topics.answer_qos()
    )
    observation_pub = publish(AgentObservation, f'{arena}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    trainer = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())

    def update(version: int, trainer_id: str) -> ModelUpdate:
        msg = encode_model_update(model_update(AgentModel(config), version=version), 0)
        msg.header.frame_id = trainer_id
        return msg

    trainer.publish(update(1, 'first trainer'))
    agent = nodes.start(
        'agent',
        node_command(
            'liom_agent_node',
            'agent_node',
            ros_arguments(arena, {'checkpoint': checkpoint(tmp_path), 'ticks_ahead': 2}),
        ),
    )
    probe.spin_until(
        lambda: observation_pub.get_subscription_count() >= 1 and answer_sub.get_publisher_count() >= 1,
        30,
        'the agent to subscribe and publish',
    )
    for step in range(3):
        _publish_tick(observation_pub, arena, config.observation_dim, step)
        if step < 2:
            probe.spin_until(lambda n=step + 1: len(answers) >= n, 60, f'the answer to tick {step}')
    # Tick 2 is held: the first trainer never reports learning from ticks 0 and 1. The model topic
    # keeps one publisher throughout (the graph never loses its trainer), as after a quick restart.
    deadline = time.monotonic() + 1.0  # time for tick 2 to arrive (without it, nothing is held)
    while time.monotonic() < deadline:
        probe.executor.spin_once(timeout_sec=0.05)
    assert len(answers) == 2
    trainer.publish(update(2, 'second trainer'))
    probe.spin_until(lambda: len(answers) >= 3, 60, 'the held tick answered for the new trainer')
    assert decode_agent_action(answers[2]).keys.step.tolist() == [2]
    assert decode_agent_action(answers[2]).model_version == 2
    probe.node.destroy_publisher(trainer)
    probe.node.destroy_subscription(answer_sub)
    nodes.stop([agent.name])
    summary = summary_line(agent.output(), 'LIOM_AGENT')
    assert summary is not None, agent.output()
    assert (summary['released_by_new_trainer'], summary['unpaced_ticks']) == (1, 0), summary


def test_a_restarted_agent_does_not_count_the_replayed_history_against_the_pace(
    nodes, probe, publish, tmp_path
):
    # The observation topic is transient-local: an agent started after an env gets the last
    # ticks it published. The env drops answers to all but the tick it holds, so these answers
    # must not hold the arena's next ticks (they did: the arena then waited for ever).
    arena = '/arena_replayed'
    config = liom_config()
    answers: list[AgentAction] = []
    answer_sub = probe.node.create_subscription(
        AgentAction, f'{arena}/{topics.AGENT_ACTION}', answers.append, topics.answer_qos()
    )
    observation_pub = publish(AgentObservation, f'{arena}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    trainer = probe.node.create_publisher(ModelUpdate, topics.MODEL, topics.model_qos())
    trainer.publish(encode_model_update(model_update(AgentModel(config), version=1), 0))

    def tick(step: int) -> None:
        _publish_tick(observation_pub, arena, config.observation_dim, step)

    for step in range(4):  # before the agent exists: its history
        tick(step)
    agent = nodes.start(
        'agent',
        node_command(
            'liom_agent_node',
            'agent_node',
            ros_arguments(arena, {'checkpoint': checkpoint(tmp_path), 'ticks_ahead': 2}),
        ),
    )
    probe.spin_until(lambda: len(answers) >= 1, 60, 'answers to the replayed history')
    replayed = len(answers)
    for step in (4, 5):  # within ticks_ahead of what the agent answered since it started
        tick(step)
        probe.spin_until(lambda n=replayed + step - 3: len(answers) >= n, 60, f'the answer to tick {step}')
    tick(6)  # beyond: held
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        probe.executor.spin_once(timeout_sec=0.05)
    steps = [decode_agent_action(m).keys.step.tolist()[0] for m in answers]
    probe.node.destroy_publisher(trainer)
    probe.node.destroy_subscription(answer_sub)
    nodes.stop([agent.name])
    summary = summary_line(agent.output(), 'LIOM_AGENT')
    assert summary is not None, agent.output()
    assert steps[-2:] == [4, 5], steps
    assert all(step < 4 for step in steps[:-2]), steps
    assert summary['unlearnable_answers'] == len(steps) - 2, summary


def test_malformed_messages_are_dropped_and_counted_and_nobody_crashes(
    nodes, probe, subscribe, publish, tmp_path
):
    action_pub = publish(AgentAction, f'{ARENA}/{topics.AGENT_ACTION}', topics.answer_qos())
    observation_pub = publish(AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    model_pub = publish(ModelUpdate, topics.MODEL, topics.model_qos())
    ticks: list[int] = []
    probe.node.create_subscription(
        AgentObservation,
        f'{ARENA}/{topics.AGENT_OBSERVATION}',
        lambda m: ticks.append(1),
        topics.stream_qos(),
    )
    # Two readers: this probe (which also publishes on agent/action) and the agent. The env
    # cannot tell a probe from an agent; its first tick must reach the real one.
    env = nodes.start(
        'env',
        node_command('liom_env_node', 'env_node', ros_args(copies=2, episodes=200, wait_for_readers=2)),
    )
    agent = nodes.start(
        'agent', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=checkpoint(tmp_path)))
    )
    probe.spin_until(
        lambda: (
            action_pub.get_subscription_count() >= 1
            and observation_pub.get_subscription_count() >= 1
            and ticks
        ),
        30,
        'both nodes to subscribe and the first tick',
    )
    keys = StepKeys(
        copy=np.array([0, 9], np.uint32), episode=np.zeros(2, np.uint64), step=np.zeros(2, np.uint32)
    )
    future = StepKeys(
        copy=np.array([0], np.uint32), episode=np.array([99], np.uint64), step=np.array([3], np.uint32)
    )
    bad_actions = [
        AgentActionBatch(arena=ARENA, keys=keys, action=np.zeros((2, 1), np.int32)),  # copy 9 unknown
        AgentActionBatch(arena=ARENA, keys=future, action=np.zeros((1, 1), np.int32)),  # future step
        AgentActionBatch(arena='/elsewhere', keys=future, action=np.zeros((1, 1), np.int32)),
    ]
    for batch in bad_actions:
        action_pub.publish(encode_agent_action(batch, 0))
    wrong_size = encode_agent_action(bad_actions[0], 0)
    wrong_size.action_dim = 3  # 2 rows of 1 value cannot be 3 components each
    action_pub.publish(wrong_size)
    small = AgentObservationBatch(
        arena=ARENA,
        keys=keys,
        observation=np.zeros((2, 5), np.float32),
        reward=np.zeros(2, np.float32),
        terminated=np.zeros(2, np.bool_),
        truncated=np.zeros(2, np.bool_),
    )
    nan = encode_agent_observation(small, 0)
    nan.observation_dim = 13
    nan.observation = [float('nan')] * 26
    for bad, warning in ((encode_agent_observation(small, 0), 'wrong observation size'), (nan, 'malformed')):
        # Sent once, the next only after the agent has dropped it: the agent keeps the last two
        # messages of agent/observation, so resending could push the env's first tick out of its
        # history before the agent had read it, and the env would wait for that tick's answer
        # forever (seen in CI on a loaded machine). Both sides are transient-local, so a reader
        # the graph counts before it is matched still gets the message.
        observation_pub.publish(bad)
        deadline = time.monotonic() + 60
        while f'dropped AgentObservation ({warning})' not in agent.output():
            assert time.monotonic() < deadline, f'the agent never dropped the {warning} observation'
            probe.spin_until(lambda: True, 1, 'nothing')
            time.sleep(0.2)
    broken_model = encode_model_update(model_update(AgentModel(liom_config()), version=5), 0)
    broken_model.checksum = '0' * 64
    model_pub.publish(broken_model)
    probe.spin_until(lambda: env.returncode() is not None, 120, 'the env node to finish its episodes')
    assert env.returncode() == 0, env.output()
    env_summary = summary_line(env.output(), 'LIOM_ENV')
    assert env_summary is not None, env.output()
    assert env_summary['episodes'] == 200
    for reason in ('unknown copy', 'future', 'other arena', 'malformed'):
        assert env_summary['dropped'].get(reason, 0) >= 1, (reason, env_summary)
    time.sleep(0.5)
    assert agent.returncode() is None, agent.output()
    nodes.stop([agent.name])
    agent_summary = summary_line(agent.output(), 'LIOM_AGENT')
    assert agent_summary is not None, agent.output()
    assert agent_summary['dropped'].get('wrong observation size', 0) >= 1, agent_summary
    assert agent_summary['dropped'].get('malformed', 0) >= 1, agent_summary
    assert agent_summary['ticks_answered'] >= 2500  # 200 episodes x 25 steps / 2 copies, all answered
    assert agent_summary['model_version'] == 0
    assert any('checksum' in reason for reason in agent_summary['rejected_models']), agent_summary


@pytest.mark.parametrize(
    ('parameters', 'message'),
    [
        ({'copies': 0}, "parameter 'copies' must be an integer in [1, 4096], got 0"),
        ({'copies': 100_000}, "parameter 'copies' must be an integer in [1, 4096], got 100000"),
        ({'action_timeout_s': -1.0}, "parameter 'action_timeout_s' must be a number > 0"),
        ({'action_timeout_s': 'soon'}, "parameter 'action_timeout_s' must be a number, got 'soon'"),
        ({'environment': 'chess'}, "parameter 'environment': unknown environment 'chess'"),
        ({'opponent_ids': '[3, 12]'}, "parameter 'opponent_ids': opponent id 12 does not exist"),
        (
            {'opponent_set': 'unseen'},
            "parameter 'opponent_set' must be one of training, held_out, got 'unseen'",
        ),
        (
            {'environment': 'liom_env_node.example_environment:signal_game', 'opponent_set': 'held_out'},
            "parameter 'opponent_set': environment 'signal_game' has no held-out opponent set",
        ),
    ],
)
def test_bad_env_configuration_stops_with_a_message_naming_the_parameter(nodes, parameters, message):
    env = nodes.start('env', node_command('liom_env_node', 'env_node', ros_args(**parameters)))
    assert nodes.wait([env.name], timeout_s=30)[env.name] == 2, env.output()
    assert message in env.output()


def test_an_agent_without_a_usable_checkpoint_stops_with_a_message(nodes, tmp_path):
    missing = nodes.start(
        'missing', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=tmp_path / 'none.npz'))
    )
    unset = nodes.start('unset', node_command('liom_agent_node', 'agent_node', ros_args()))
    codes = nodes.wait([missing.name, unset.name], timeout_s=30)
    assert codes == {'missing': 2, 'unset': 2}
    assert "parameter 'checkpoint':" in missing.output()
    assert 'no such checkpoint file' in missing.output()
    assert "parameter 'checkpoint' must name an execution checkpoint file" in unset.output()


def test_a_recorded_bag_reads_back_with_the_published_counts_and_values(nodes, probe, tmp_path):
    from liom_trainer.bags import message_counts, read_messages

    recorder, agent, env = start_recorded_arena(nodes, probe, tmp_path, 'run', copies=3, episodes=12, seed=1)
    probe.spin_until(lambda: env.returncode() is not None, 120, 'the env node to finish')
    env_summary = summary_line(env.output(), 'LIOM_ENV')
    assert env_summary is not None, env.output()
    assert env_summary['unacknowledged'] == []  # the env left once the recorder had everything
    nodes.stop([agent.name])
    agent_summary = summary_line(agent.output(), 'LIOM_AGENT')
    assert agent_summary is not None
    assert agent_summary['unacknowledged'] == []  # the agent left once the recorder had its answers
    nodes.signal(recorder.name, signal.SIGTERM)
    assert nodes.wait([recorder.name], timeout_s=30)[recorder.name] == 0, recorder.output()
    recorded = summary_line(recorder.output(), 'LIOM_RECORDER')
    assert recorded is not None, recorder.output()
    bag = tmp_path / 'run'
    counts = message_counts(bag)
    published = {f'{ARENA}/{topic}': count for topic, count in env_summary['published'].items()}
    for topic, count in published.items():
        assert counts[topic] == count, topic
    answered = agent_summary['ticks_answered']
    assert counts[f'{ARENA}/agent/action'] == counts[f'{ARENA}/agent/embedding'] == answered
    assert counts == recorded['messages']
    # Values: replaying the bag's actions through the same environment (seed 1, 3 copies)
    # reproduces the bag's observations exactly.
    from liom_env_node.arena import Arena
    from liom_env_node.environments import builtin_environment
    from liom_env_node.lockstep import Lockstep
    from liom_env_node.pettingzoo_vector import make_vector_env

    spec = builtin_environment('speaker_listener')
    lockstep = Lockstep(Arena(make_vector_env(spec, 3, 1), spec.make_opponents(), None, 1), 1)
    tick = lockstep.reset()
    ticks = [
        batch
        for batch in (
            decode_agent_observation(m.message) for m in read_messages(bag, [f'{ARENA}/agent/observation'])
        )
        if not (batch.terminated.any() or batch.truncated.any())
    ]
    actions = [decode_agent_action(m.message) for m in read_messages(bag, [f'{ARENA}/agent/action'])]
    assert len(ticks) == len(actions) == published[f'{ARENA}/agent/observation'] - 4  # 4 rounds of finals
    for batch, answer in zip(ticks, actions, strict=True):
        np.testing.assert_array_equal(batch.observation, tick.observation)
        np.testing.assert_array_equal(batch.keys.step, tick.step)
        lockstep.answer(np.arange(3), tick.episode, tick.step, answer.action.astype(np.int64))
        tick = lockstep.step()


def test_the_execute_profile_runs_env_and_agent_on_local_topics_and_tears_down(ros_domain, tmp_path):
    argv = ['execute', '--checkpoint', str(checkpoint(tmp_path)), '--copies', '2', '--episodes', '10']
    processes = run_launch(argv, tmp_path / 'logs', timeout_s=120)
    assert set(processes) == {'env0', 'agent0'}
    assert all(p['exit'] == 0 for p in processes.values()), processes
    env = processes['env0']['summary']
    assert env['episodes'] == 10
    assert set(env['published']) == {'agent/observation'}  # no privileged topic in execution


def test_one_trainer_learns_from_two_arenas_and_resumes_after_a_restart(nodes, probe, tmp_path):
    from liom_env_node.environments import builtin_environment
    from liom_trainer.config import TrainConfig
    from liom_trainer.training import build_learner

    spec = builtin_environment('speaker_listener')
    path = tmp_path / 'initial.npz'  # the model the trainer starts from (its own seed's)
    trainers = TrainConfig.from_preset('default')  # the trainer node's configuration
    save_execution_checkpoint(path, build_learner(trainers, spec, spec.spaces()).model)
    run_dir = tmp_path / 'run'
    trainer_args = [
        '-p', "arenas:=['/arena_0', '/arena_1']",
        '-p', f'run_dir:={run_dir}',
    ]  # fmt: skip

    def start_trainer(name: str, steps: int):
        return nodes.start(
            name, node_command('liom_trainer', 'trainer_node', [*trainer_args, '-p', f'total_steps:={steps}'])
        )

    first = start_trainer('trainer-1', 2000)
    for k in (0, 1):
        arena = f'/arena_{k}'
        nodes.start(
            f'agent{k}',
            node_command(
                'liom_agent_node',
                'agent_node',
                ros_arguments(arena, {'checkpoint': path, 'ticks_ahead': 10}),
            ),
        )
        nodes.start(
            f'env{k}',
            node_command(
                'liom_env_node',
                'env_node',
                [
                    '-r',
                    f'__ns:={arena}',
                    '-p',
                    'copies:=2',
                    '-p',
                    f'seed:={k}',
                    '-p',
                    'action_timeout_s:=3.0',
                ],
            ),
        )
    probe.spin_until(lambda: first.returncode() is not None, 120, 'the first trainer to reach 2,000 steps')
    assert first.returncode() == 0, first.output()
    summary = summary_line(first.output(), 'LIOM_TRAINER')
    assert summary is not None, first.output()
    assert summary['steps'] >= 2000
    for k in (0, 1):  # both arenas fed it, on every stream LIOM needs
        for topic in ('agent/observation', 'agent/action', 'opponent/observation', 'opponent/action'):
            assert summary['received'][f'/arena_{k}/{topic}'] > 0, (k, topic)
    assert (run_dir / 'checkpoint.npz').is_file()
    assert (run_dir / 'agent.npz').is_file()
    updates = summary['updates']
    second = start_trainer('trainer-2', 4000)
    probe.spin_until(
        lambda: second.returncode() is not None, 120, 'the restarted trainer to reach 4,000 steps'
    )
    assert f'resuming {run_dir} at update {updates}' in second.output(), second.output()
    resumed = summary_line(second.output(), 'LIOM_TRAINER')
    assert resumed is not None
    assert resumed['updates'] > updates
    # The writers' histories replayed what the arenas published before the restart: not learned from.
    assert any(kind.endswith('from before the start') for kind in resumed['dropped']), resumed
    assert resumed['steps'] >= 4000
    for k in (0, 1):  # the agents kept taking the newer models
        nodes.stop([f'agent{k}'])
        agent = summary_line(nodes.processes[f'agent{k}'].output(), 'LIOM_AGENT')
        assert agent is not None
        assert agent['model_version'] > updates, agent
        # The restarted trainer republishes the version of its checkpoint first: not newer.
        assert all('not newer' in reason for reason in agent['rejected_models']), agent


def test_the_env_node_runs_from_its_shipped_parameter_file(nodes, probe, tmp_path):
    from liom_env_node.env_node import parameter_file

    shipped = parameter_file('double_speaker_listener')
    assert shipped.is_file()
    agent_checkpoint = tmp_path / 'dsl.npz'
    save_execution_checkpoint(
        agent_checkpoint,
        AgentModel(
            liom_config(observation_dim=18, action_sizes=(5, 5), environment='double_speaker_listener')
        ),
    )
    nodes.start('agent', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=agent_checkpoint)))
    env = nodes.start(
        'env',
        node_command(
            'liom_env_node',
            'env_node',
            ['-r', f'__ns:={ARENA}', '--params-file', str(shipped), '-p', 'episodes:=20'],
        ),
    )
    probe.spin_until(lambda: env.returncode() is not None, 120, 'the env node to finish')
    summary = summary_line(env.output(), 'LIOM_ENV')
    assert summary is not None, env.output()
    assert summary['environment'] == 'double_speaker_listener'
    assert summary['episodes'] >= 20
    assert summary['ticks'] == 25 * 2  # 10 copies (the file's) x 2 rounds of 25-step episodes


def test_a_bad_value_in_a_parameter_file_is_named(nodes, tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    environment: speaker_listener\n    copies: 0\n')
    env = nodes.start('env', node_command('liom_env_node', 'env_node', ['--params-file', str(bad)]))
    assert nodes.wait([env.name], timeout_s=30)[env.name] == 2, env.output()
    assert "parameter 'copies' must be an integer in [1, 4096], got 0" in env.output()


def test_sigterm_to_every_node_leaves_no_process_and_a_readable_bag(nodes, probe, subscribe, tmp_path):
    import os

    from liom_trainer.bags import message_counts

    start_recorded_arena(nodes, probe, tmp_path, 'term', copies=2)
    ticks = subscribe(AgentObservation, f'{ARENA}/{topics.AGENT_OBSERVATION}', topics.stream_qos())
    probe.spin_until(lambda: len(ticks) >= 20, 60, 'twenty ticks')
    for name in ('env', 'agent', 'recorder'):
        nodes.signal(name, signal.SIGTERM)
    codes = nodes.wait(['env', 'agent', 'recorder'], timeout_s=20)
    assert codes == {'env': 0, 'agent': 0, 'recorder': 0}, {
        n: p.output()[-2000:] for n, p in nodes.processes.items()
    }
    for process in nodes.processes.values():
        with pytest.raises(ProcessLookupError):
            os.killpg(process.popen.pid, 0)  # nothing of its session is left
    counts = message_counts(tmp_path / 'term')
    assert counts[f'{ARENA}/agent/observation'] > 10
    assert counts[f'{ARENA}/agent/action'] > 10


def test_a_recorder_killed_mid_run_leaves_a_bag_that_recovers_and_trains(nodes, probe, tmp_path):
    from liom_trainer.bag_recovery import recover_bag, scan_mcap
    from liom_trainer.bags import message_counts
    from liom_trainer.offline import train_opponent_model

    recorder, _, _ = start_recorded_arena(
        nodes, probe, tmp_path, 'killed', recorder_parameters={'flush_period_s': 0.2}, copies=2
    )
    live = tmp_path / 'killed' / 'killed.mcap'

    def flushed() -> dict[str, int]:
        return scan_mcap(live).counts() if live.exists() else {}

    # Past the first episodes on disk: its two copies end them on the same tick (25-step
    # episodes), so two episode ends alone can mean exactly 25 ticks of each step topic.
    step_topics = [
        f'{ARENA}/{topic}'
        for topic in (
            'agent/observation',
            'agent/action',
            'agent/embedding',
            'opponent/observation',
            'opponent/action',
        )
    ]

    def past_the_first_episodes() -> bool:
        counts = flushed()
        return counts.get(f'{ARENA}/opponent/episode', 0) >= 2 and all(
            counts.get(topic, 0) > 25 for topic in step_topics
        )

    probe.spin_until(past_the_first_episodes, 120, 'more than the first episodes flushed')
    before = flushed()
    nodes.signal(recorder.name, signal.SIGKILL)
    assert nodes.wait([recorder.name], timeout_s=30)[recorder.name] == -signal.SIGKILL
    assert 'LIOM_RECORDER' not in recorder.output()  # no clean close happened
    assert not (tmp_path / 'killed' / 'metadata.yaml').exists()
    nodes.stop(['env', 'agent'])
    out, scan = recover_bag(tmp_path / 'killed')
    counts = message_counts(out)
    assert counts == scan.counts()
    for topic, count in before.items():
        assert counts[topic] >= count, topic  # nothing flushed before the kill is lost
    for topic in step_topics:
        assert counts[topic] > 25, (topic, counts)
    _, history = train_opponent_model(checkpoint(tmp_path), [out], out, epochs=1)
    assert history[0].predictions >= 2 * 25  # two copies' first episodes at least


@pytest.mark.parametrize('period', [0.0, -1.0])
def test_a_recorder_without_a_positive_flush_period_stops_naming_it(nodes, tmp_path, period):
    recorder = nodes.start(
        'recorder',
        node_command(
            'liom_trainer',
            'recorder_node',
            ros_arguments(None, {'bag_dir': tmp_path, 'name': 'bag', 'flush_period_s': period}),
        ),
    )
    assert nodes.wait([recorder.name], timeout_s=30)[recorder.name] == 2, recorder.output()
    assert f"parameter 'flush_period_s' must be positive, got {period}" in recorder.output()


def test_a_second_env_in_an_occupied_arena_stops_naming_the_first(nodes, probe):
    first = nodes.start(
        'env-first',
        node_command('liom_env_node', 'env_node', [*ros_args(copies=2), '-r', f'__node:={FIRST_ENV}']),
    )
    probe.spin_until(lambda: probe.has_node(FIRST_ENV, ARENA), 30, 'the first env node')
    second = nodes.start(
        'env-second',
        node_command('liom_env_node', 'env_node', ros_args(environment='double_speaker_listener')),
    )
    assert nodes.wait([second.name], timeout_s=60)[second.name] == 2, second.output()
    assert f'{ARENA} already has an env node' in second.output()
    assert "2 copies of 'speaker_listener'" in second.output()
    assert first.returncode() is None, first.output()  # the first keeps the arena
    probe.spin_until(lambda: 'a second env node (' in first.output(), 30, 'the refusal in the first env')
    nodes.stop([first.name])
    summary = summary_line(first.output(), 'LIOM_ENV')
    assert summary is not None, first.output()
    assert summary['envs_refused'] == 1


HELD_ENVIRONMENT = """
import os
import time
from pathlib import Path

from liom_env_node.environments import builtin_environment


def spec():
    # Held until the test creates the release file: the node has joined the graph, its
    # environment has not loaded yet.
    release = Path(os.environ['LIOM_TEST_RELEASE'])
    for _ in range(6000):
        if release.exists():
            break
        time.sleep(0.02)
    return builtin_environment('speaker_listener')
"""


def test_the_env_node_seen_first_keeps_the_arena_however_long_its_environment_loads(nodes, probe, tmp_path):
    # The first env node is in the graph but still loading its environment when the second one
    # claims the arena: the first one's claim still comes first (it dates from joining the graph).
    (tmp_path / 'held_environment.py').write_text(HELD_ENVIRONMENT)
    release = tmp_path / 'release'
    held = {'PYTHONPATH': f'{tmp_path}:{os.environ.get("PYTHONPATH", "")}', 'LIOM_TEST_RELEASE': str(release)}
    first = nodes.start(
        'env-first',
        node_command(
            'liom_env_node',
            'env_node',
            [*ros_args(environment='held_environment:spec', copies=2), '-r', f'__node:={FIRST_ENV}'],
        ),
        env=held,
    )
    probe.spin_until(lambda: probe.has_node(FIRST_ENV, ARENA), 30, 'the first env node in the graph')
    second = nodes.start(
        'env-second',
        node_command('liom_env_node', 'env_node', ros_args(environment='double_speaker_listener', copies=3)),
    )
    probe.spin_until(
        lambda: 'double_speaker_listener: 3 copies' in second.output(), 60, 'the second env node running'
    )
    assert 'speaker_listener: 2 copies' not in first.output(), first.output()  # still loading
    release.touch()
    assert nodes.wait([second.name], timeout_s=60)[second.name] == 2, second.output()
    assert f'{ARENA} already has an env node' in second.output()
    assert "2 copies of 'speaker_listener'" in second.output()
    probe.spin_until(lambda: 'a second env node (' in first.output(), 30, 'the refusal in the first env')
    assert first.returncode() is None, first.output()
    nodes.stop([first.name])


def test_an_agent_whose_checkpoint_does_not_fit_the_arena_stops_naming_both(nodes, tmp_path):
    agent = nodes.start(
        'agent', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=checkpoint(tmp_path)))
    )
    env = nodes.start(
        'env', node_command('liom_env_node', 'env_node', ros_args(environment='double_speaker_listener'))
    )
    assert nodes.wait([agent.name], timeout_s=60)[agent.name] == 2, agent.output()
    output = agent.output()
    assert "is a 'liom' model of 'speaker_listener' (observation 13, actions [5])" in output
    assert f"{ARENA} runs 'double_speaker_listener'" in output
    assert "environment 'speaker_listener' vs 'double_speaker_listener'" in output
    assert 'LIOM_AGENT' not in output
    nodes.stop([env.name])


def test_a_trainer_of_another_environment_stops_naming_both(nodes, tmp_path):
    trainer = nodes.start(
        'trainer',
        node_command(
            'liom_trainer',
            'trainer_node',
            ros_arguments(
                None, {'env': 'double_speaker_listener', 'method': 'nom', 'run_dir': tmp_path / 'run'}
            ),
        ),
    )
    env = nodes.start('env', node_command('liom_env_node', 'env_node', ros_args()))
    assert nodes.wait([trainer.name], timeout_s=120)[trainer.name] == 2, trainer.output()
    assert "this trainer trains 'nom' on 'double_speaker_listener'" in trainer.output()
    assert f"{ARENA} runs 'speaker_listener'" in trainer.output()
    nodes.stop([env.name])


def test_a_trainer_on_a_run_directory_in_use_stops_naming_it(nodes, tmp_path):
    run = tmp_path / 'run'
    run.mkdir()
    with RunDirectoryLock(run):
        trainer = nodes.start(
            'trainer', node_command('liom_trainer', 'trainer_node', ros_arguments(None, {'run_dir': run}))
        )
        assert nodes.wait([trainer.name], timeout_s=120)[trainer.name] == 2, trainer.output()
    assert f"parameter 'run_dir': {run} is in use: another training is writing to it" in trainer.output()
    assert list(run.iterdir()) == []


def test_an_agent_fed_models_of_another_method_stops_naming_the_trainer(nodes, tmp_path):
    # The trainer fits the arena and keeps running, so its first model reaches the agent however
    # late the agent's subscription matches (a trainer that exits at once may take it along).
    trainer = nodes.start(
        'trainer',
        node_command(
            'liom_trainer',
            'trainer_node',
            ros_arguments(None, {'env': 'speaker_listener', 'method': 'nom', 'run_dir': tmp_path / 'run'}),
        ),
    )
    agent = nodes.start(
        'agent', node_command('liom_agent_node', 'agent_node', ros_args(checkpoint=checkpoint(tmp_path)))
    )
    env = nodes.start('env', node_command('liom_env_node', 'env_node', ros_args()))
    assert nodes.wait([agent.name], timeout_s=120)[agent.name] == 2, agent.output()
    assert "the trainer on /liom/model publishes 'nom' models of 'speaker_listener'" in agent.output()
    nodes.stop([trainer.name, env.name])


def test_the_train_profile_trains_over_ros_and_stops_at_its_steps(ros_domain, tmp_path):
    argv = ['train', '--copies', '2', '--steps', '2000', '--run-dir', str(tmp_path / 'run')]
    processes = run_launch(argv, tmp_path / 'logs', timeout_s=180)
    assert set(processes) == {'env0', 'agent0', 'trainer'}
    assert all(p['exit'] == 0 for p in processes.values()), processes
    trainer = processes['trainer']['summary']
    assert trainer['steps'] >= 2000
    assert trainer['policy_lag_max'] == 0  # exact on-policy: each chunk learned by the model that acted
    agent = processes['agent0']['summary']
    assert agent['model_version'] > 1
    assert agent['unpaced_ticks'] == 0
    assert (tmp_path / 'run' / 'initial_agent.npz').is_file()  # the trainer's initial model
    assert (tmp_path / 'run' / 'agent.npz').is_file()


def test_exact_on_policy_training_over_ros_does_not_depend_on_timing(ros_domain, tmp_path):
    from liom_agent_node.agent_model import load_execution_checkpoint

    weights = []
    for run in ('first', 'second'):
        argv = ['train', '--copies', '2', '--steps', '3000', '--run-dir', str(tmp_path / run)]
        processes = run_launch(argv, tmp_path / f'logs-{run}', timeout_s=180)
        assert processes['trainer']['summary']['steps'] >= 3000
        weights.append(load_execution_checkpoint(tmp_path / run / 'agent.npz').state_dict())
    # Every tick acted by the same model in both runs, whatever the processes' timing.
    for name, value in weights[0].items():
        assert torch.equal(value, weights[1][name]), name
