"""The views over DDS: the env node's arena markers, received by a probe from real node processes."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tests.model_configs import liom_config
from visualization_msgs.msg import Marker, MarkerArray

from liom_agent_node.agent_model import AgentModel, save_execution_checkpoint
from liom_msgs_py import topics
from liom_trainer.processes import node_command, ros_arguments, summary_line

pytestmark = pytest.mark.ros

ARENA = '/arena_0'


def agent_checkpoint(tmp_path: Path) -> Path:
    torch.manual_seed(0)
    path = tmp_path / 'agent.npz'
    save_execution_checkpoint(path, AgentModel(liom_config()))
    return path


def markers_by_key(array: MarkerArray) -> dict[tuple[str, int], Marker]:
    return {(m.ns, m.id): m for m in array.markers[1:]}


def test_an_env_node_with_markers_on_publishes_its_arena_view(nodes, probe, tmp_path):
    received: list[MarkerArray] = []
    subscription = probe.node.create_subscription(
        MarkerArray, f'{ARENA}/{topics.ARENA_MARKERS}', received.append, topics.view_qos()
    )
    try:
        nodes.start(
            'agent',
            node_command(
                'liom_agent_node',
                'agent_node',
                ros_arguments(ARENA, {'checkpoint': agent_checkpoint(tmp_path)}),
            ),
        )
        env_parameters = {'copies': 3, 'seed': 1, 'markers_hz': 20, 'markers_copy': 2}
        env = nodes.start(
            'env', node_command('liom_env_node', 'env_node', ros_arguments(ARENA, env_parameters))
        )

        def captions() -> set[str]:
            return {markers_by_key(array)[('caption', 0)].text for array in received}

        # Several different frames: the view follows the running episodes.
        probe.spin_until(lambda: len(captions()) >= 3, 60, 'three different frames of the arena view')
        nodes.stop([env.name])
    finally:
        probe.node.destroy_subscription(subscription)
    for array in received:
        assert array.markers[0].action == Marker.DELETEALL
        shown = markers_by_key(array)
        assert sorted(i for ns, i in shown if ns == 'landmarks') == [0, 1, 2]
        assert sorted(i for ns, i in shown if ns == 'agents') == [0, 1]
        assert shown[('caption', 0)].text.startswith('copy 2 | episode ')
        assert ' | opponent ' in shown[('caption', 0)].text  # the privileged topics are on
    summary = summary_line(env.output(), 'LIOM_ENV')
    assert summary is not None, env.output()
    assert summary['published'][topics.ARENA_MARKERS] >= len(received)
    assert summary['ticks'] > 0


def test_markers_for_an_environment_without_a_view_stop_the_env_naming_the_parameter(nodes):
    parameters = {'environment': 'liom_env_node.example_environment:signal_game', 'markers_hz': 5}
    env = nodes.start('env', node_command('liom_env_node', 'env_node', ros_arguments(ARENA, parameters)))
    assert nodes.wait([env.name], timeout_s=30)[env.name] == 2, env.output()
    assert "parameter 'markers_hz': PettingZooVectorEnv has no arena view" in env.output()


def test_a_trainer_with_the_embedding_view_on_publishes_it_and_logs_for_tensorboard(nodes, probe, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from liom_env_node.environments import builtin_environment
    from liom_trainer.config import TrainConfig
    from liom_trainer.training import build_learner

    spec = builtin_environment('speaker_listener')
    initial = tmp_path / 'initial.npz'  # the model the trainer starts from (its own seed's)
    trainers = TrainConfig.from_preset('default')  # the trainer node's configuration
    save_execution_checkpoint(initial, build_learner(trainers, spec, spec.spaces()).model)
    board = tmp_path / 'board'
    received: list[MarkerArray] = []
    subscription = probe.node.create_subscription(
        MarkerArray, f'{ARENA}/{topics.EMBEDDING_MARKERS}', received.append, topics.view_qos()
    )
    trainer_parameters = {
        'arenas': [ARENA],
        'run_dir': str(tmp_path / 'run'),
        'total_steps': 2000,
        'checkpoint_every_updates': 40,
        'embedding_view_hz': 10,
        'embedding_view_episodes': 20,
        'tensorboard_dir': str(board),
    }
    try:
        trainer = nodes.start(
            'trainer', node_command('liom_trainer', 'trainer_node', ros_arguments(None, trainer_parameters))
        )
        nodes.start(
            'agent',
            node_command(
                'liom_agent_node',
                'agent_node',
                ros_arguments(ARENA, {'checkpoint': initial, 'ticks_ahead': 10}),
            ),
        )
        nodes.start('env', node_command('liom_env_node', 'env_node', ros_arguments(ARENA, {'copies': 2})))
        probe.spin_until(lambda: trainer.returncode() is not None, 120, 'the trainer to reach 2,000 steps')
        probe.spin_until(lambda: bool(received), 10, 'a frame of the embedding view')
    finally:
        probe.node.destroy_subscription(subscription)
    assert trainer.returncode() == 0, trainer.output()
    summary = summary_line(trainer.output(), 'LIOM_TRAINER')
    assert summary is not None, trainer.output()
    assert summary['received'][f'{ARENA}/{topics.AGENT_EMBEDDING}'] > 0
    assert summary['embedding_views'] >= len(received)
    last = markers_by_key(received[-1])
    cloud = last[('embedding', 0)]
    assert cloud.type == Marker.POINTS
    assert len(cloud.points) == len(cloud.colors) > 1
    legend = sorted(m.text for (ns, _), m in last.items() if ns == 'legend')
    assert legend
    assert all(text.startswith('opponent ') and text != 'opponent unknown' for text in legend), legend
    assert f'{ARENA}: mu(z) of the last ' in last[('caption', 0)].text
    events = EventAccumulator(str(board))
    events.Reload()
    logged = [event.step for event in events.Scalars('update/policy_loss')]
    assert logged == sorted(set(logged))
    assert logged[-1] == summary['steps']  # the final checkpoint
    assert len(logged) >= summary['updates'] // 40
    assert all(event.value > 0 for event in events.Scalars('progress/steps_per_second'))
    assert [event.value for event in events.Scalars('progress/updates')][-1] == summary['updates']


@pytest.mark.parametrize(
    ('parameters', 'message'),
    [
        (
            {'method': 'nom', 'embedding_view_hz': 2},
            "parameter 'embedding_view_hz': method 'nom' has no embedding",
        ),
        ({'embedding_view_hz': -1.0}, "parameter 'embedding_view_hz' must be a number >= 0, got -1.0"),
        ({'embedding_view_episodes': 0}, "parameter 'embedding_view_episodes' must be >= 1, got 0"),
        (
            {'tensorboard_dir': '{file}'},
            "parameter 'tensorboard_dir': TensorBoard log directory {file} is a file",
        ),
    ],
)
def test_a_bad_view_or_log_parameter_stops_the_trainer_naming_it(nodes, tmp_path, parameters, message):
    taken = tmp_path / 'taken'
    taken.write_text('')
    chosen = {name: str(value).format(file=taken) for name, value in parameters.items()}
    chosen['run_dir'] = str(tmp_path / 'run')
    trainer = nodes.start(
        'trainer', node_command('liom_trainer', 'trainer_node', ros_arguments(None, chosen))
    )
    assert nodes.wait([trainer.name], timeout_s=60)[trainer.name] == 2, trainer.output()
    assert message.format(file=taken) in trainer.output()
