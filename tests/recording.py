"""A real arena recorded into a bag: recorder, agent and env node processes over DDS (for ROS tests)."""

from __future__ import annotations

import signal
from pathlib import Path

import torch
from tests.model_configs import liom_config

from liom_agent_node.agent_model import AgentModel, save_execution_checkpoint
from liom_env_node.environments import builtin_environment
from liom_trainer.processes import node_command, ros_arguments

ARENA = '/arena_0'


def checkpoint(tmp_path: Path, seed: int = 0, environment: str = 'speaker_listener') -> Path:
    """An untrained LIOM agent (latent 8) for ``environment``, as an execution checkpoint in ``tmp_path``."""
    spaces = builtin_environment(environment).spaces()
    config = liom_config(
        spaces.controlled_observation_dim, spaces.controlled_action_sizes, environment=environment
    )
    torch.manual_seed(seed)
    path = tmp_path / f'{environment}_agent{seed}.npz'
    save_execution_checkpoint(path, AgentModel(config))
    return path


def start_recorded_arena(
    nodes,
    probe,
    tmp_path: Path,
    bag: str,
    recorder_parameters: dict[str, object] | None = None,
    environment: str = 'speaker_listener',
    **env_parameters: object,
):
    """A recorder of every topic into ``tmp_path/bag``, then the agent and env node it records."""
    recording = {'bag_dir': tmp_path, 'name': bag, **(recorder_parameters or {})}
    recorder = nodes.start(
        'recorder', node_command('liom_trainer', 'recorder_node', ros_arguments(None, recording))
    )
    probe.spin_until(lambda: 'recording 7 topics' in recorder.output(), 30, 'the recorder to subscribe')
    # The env and the recorder read the agent's answers from the first one.
    answer_readers = {'wait_for_readers': 2, 'wait_for_embedding_readers': 1}
    agent_checkpoint = checkpoint(tmp_path, environment=environment)
    agent = nodes.start(
        'agent',
        node_command(
            'liom_agent_node',
            'agent_node',
            ros_arguments(ARENA, {'checkpoint': agent_checkpoint, **answer_readers}),
        ),
    )
    readers = {'wait_for_readers': 2, 'wait_for_privileged_readers': 1}  # the agent and the recorder
    env = nodes.start(
        'env',
        node_command(
            'liom_env_node',
            'env_node',
            ros_arguments(ARENA, {'environment': environment, **readers, **env_parameters}),
        ),
    )
    return recorder, agent, env


def record_episodes(
    nodes, probe, tmp_path: Path, bag: str, environment: str = 'speaker_listener', **env_parameters: object
) -> Path:
    """Record an arena until its env node has played its ``episodes``; return the closed bag.

    The env and the agent leave once the recorder has acknowledged all they published, so the bag
    holds every message of the run.
    """
    recorder, agent, env = start_recorded_arena(
        nodes, probe, tmp_path, bag, None, environment, **env_parameters
    )
    probe.spin_until(lambda: env.returncode() is not None, 180, 'the env node to finish its episodes')
    assert env.returncode() == 0, env.output()
    nodes.stop([agent.name])
    nodes.signal(recorder.name, signal.SIGTERM)
    assert nodes.wait([recorder.name], timeout_s=30)[recorder.name] == 0, recorder.output()
    return tmp_path / bag
