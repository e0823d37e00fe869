"""The trainer runs an environment registered through the user-environment interface."""

from __future__ import annotations

import csv

from liom_agent_node.agent_model import load_execution_checkpoint
from liom_trainer.config import TrainConfig
from liom_trainer.training import train

EXAMPLE = 'liom_env_node.example_environment:signal_game'


def test_liom_trains_on_the_documented_example_through_pettingzoo(tmp_path):
    config = TrainConfig(env=EXAMPLE, total_steps=600, num_envs=3, eval_every_episodes=30, eval_episodes=6)
    train(config, tmp_path, progress_stream=None, log=lambda _: None)
    with (tmp_path / 'evaluation.csv').open(newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) >= 2
    assert int(rows[-1]['step']) == 600
    agent = load_execution_checkpoint(tmp_path / 'agent.npz')
    assert agent.config.environment == 'signal_game'
    assert agent.config.latent_dim == 15
