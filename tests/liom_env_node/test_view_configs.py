"""The shipped RViz config and Foxglove layout show the views the nodes publish, as they publish them."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import yaml  # type: ignore[import-untyped]  # PyYAML (a ROS dependency) ships no types
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from liom_env_node.markers import FRAME_ID
from liom_msgs_py import topics

CONFIG = Path(str(resources.files('liom_env_node') / 'config'))
ARENA = '/arena_0'
VIEW_TOPICS = {f'{ARENA}/{topics.ARENA_MARKERS}', f'{ARENA}/{topics.EMBEDDING_MARKERS}'}


def test_the_rviz_config_shows_both_views_in_their_frame_with_a_matching_qos():
    config = yaml.safe_load((CONFIG / 'views.rviz').read_text())
    manager = config['Visualization Manager']
    assert manager['Global Options']['Fixed Frame'] == FRAME_ID
    displays = [d for d in manager['Displays'] if d['Class'] == 'rviz_default_plugins/MarkerArray']
    assert {d['Topic']['Value'] for d in displays} == VIEW_TOPICS
    offered = topics.view_qos()
    assert offered.reliability == ReliabilityPolicy.RELIABLE
    assert offered.durability == DurabilityPolicy.VOLATILE
    for display in displays:
        assert display['Enabled'] is True
        # A reliable or best-effort, volatile reader matches the views' writers.
        assert display['Topic']['Reliability Policy'] in ('Reliable', 'Best Effort')
        assert display['Topic']['Durability Policy'] == 'Volatile'


def test_the_foxglove_layout_opens_a_3d_panel_on_both_views():
    layout = json.loads((CONFIG / 'views_foxglove.json').read_text())
    panel = layout['configById'][layout['layout']]
    assert layout['layout'].startswith('3D!')
    assert panel['followTf'] == FRAME_ID
    assert {topic for topic, settings in panel['topics'].items() if settings['visible']} == VIEW_TOPICS
