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
