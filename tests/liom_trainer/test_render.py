"""Tests of liom_trainer.render: animations and embedding figures of recorded episodes, frame by frame."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from PIL.GifImagePlugin import GifImageFile
from tests.bag_files import records, rollout_batches, write_bag
from tests.recording import ARENA, record_episodes

from liom_env_node.particles import HORIZON
from liom_msgs_py import AgentEmbeddingBatch, OpponentEpisodeBatch
from liom_trainer.bag_steps import read_bag_steps
from liom_trainer.cli import main
from liom_trainer.render import render_bag


def assert_drawn(image: Image.Image) -> None:
    """Not blank: many colours, not one flat field."""
    pixels = np.asarray(image.convert('RGB')).reshape(-1, 3)
    assert pixels.std() > 10
    assert len(np.unique(pixels, axis=0)) > 8


def gif_frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as gif:
        assert isinstance(gif, GifImageFile)
        frames = []
        for index in range(gif.n_frames):
            gif.seek(index)
            assert_drawn(gif)
            frames.append(np.asarray(gif.convert('RGB')))
    return frames


@pytest.mark.ros
def test_a_bag_recorded_from_real_nodes_renders_one_frame_per_step_and_its_embeddings(
    nodes, probe, tmp_path, capsys
):
    bag = record_episodes(nodes, probe, tmp_path, 'run', copies=2, episodes=4, seed=1)
    gif, png = tmp_path / 'episodes.gif', tmp_path / 'mu.png'
    argv = [
        'render',
        str(bag),
        '--copy',
        '1',
        '--episodes',
        '0',
        '1',
        '--out',
        str(gif),
        '--embedding-out',
        str(png),
    ]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert (
        f'wrote {gif}: {2 * HORIZON} frames, episodes 0, 1 of copy 1 in {ARENA} (speaker_listener)' in printed
    )
    assert f'wrote {png}: the first two principal components of mu(z) (8 dimensions)' in printed
    frames = gif_frames(gif)
    assert len(frames) == 2 * HORIZON  # both episodes ran to the time limit
    assert not np.array_equal(frames[0], frames[HORIZON - 1])  # the listener moved, the text changed
    assert not np.array_equal(frames[0], frames[HORIZON])  # a new episode: other landmarks
    with Image.open(png) as figure:
        assert figure.format == 'PNG'
        assert figure.size[0] > 300
        assert_drawn(figure)


@pytest.mark.parametrize('environment', ['double_speaker_listener', 'level_based_foraging'])
def test_the_other_environments_render_from_their_bags(tmp_path, environment):
    bag = write_bag(tmp_path / 'bag', records(rollout_batches(environment, 2, 20, seed=3)))
    summary = render_bag(bag, tmp_path / 'e.gif', tmp_path / 'e.png', copy=1, episodes=[0])
    rows = read_bag_steps(bag)
    assert (
        summary.frames
        == len(gif_frames(tmp_path / 'e.gif'))
        == int(((rows.copy == 1) & (rows.episode == 0)).sum())
    )
    assert summary.frames > 10
    assert summary.environment == environment
    assert summary.embedding == tmp_path / 'e.png'
    with Image.open(tmp_path / 'e.png') as figure:
        assert_drawn(figure)


def test_without_embeddings_the_animation_is_written_and_the_missing_figure_explained(tmp_path, capsys):
    batches = [
        b
        for b in rollout_batches('speaker_listener', 1, 12, seed=0)
        if not isinstance(b, AgentEmbeddingBatch)
    ]
    bag = write_bag(tmp_path / 'bag', records(batches))
    assert main(['render', str(bag)]) == 0
    printed = capsys.readouterr().out
    assert 'no embedding figure: the steps drawn have no embedding' in printed
    assert len(gif_frames(tmp_path / 'bag_copy0.gif')) == 11  # the recording ends inside episode 0
    assert not (tmp_path / 'bag_copy0_embedding.png').exists()


def test_a_bag_that_names_no_environment_needs_env(tmp_path, capsys):
    batches = [
        b
        for b in rollout_batches('speaker_listener', 1, 6, seed=0)
        if not isinstance(b, OpponentEpisodeBatch)
    ]
    bag = write_bag(tmp_path / 'bag', records(batches))
    assert main(['render', str(bag)]) == 2
    assert 'name it with --env' in capsys.readouterr().err
    assert main(['render', str(bag), '--env', 'speaker_listener', '--out', str(tmp_path / 'x.gif')]) == 0
    assert len(gif_frames(tmp_path / 'x.gif')) == 5


@pytest.mark.parametrize(
    ('arguments', 'error'),
    [
        (
            ['--out', '{tmp}/a.mp4'],
            '{tmp}/a.mp4: an MP4 needs ffmpeg, which is not on PATH; write a GIF instead',
        ),
        (['--out', '{tmp}/a.avi'], '{tmp}/a.avi: an animation is written as .gif or .mp4, not .avi'),
        (['--fps', '0'], '--fps must be positive, got 0'),
        (['--copy', '5'], 'arena /arena_0 has no steps of copy 5 (copies with steps: 0, 1)'),
        (['--episodes', '0', '9'], 'copy 0 of /arena_0 has no steps of episode [9] (it has: 0, 1)'),
        (['--arena', '/arena_3'], '{tmp}/bag holds no arena /arena_3 (it holds: /arena_0)'),
        (
            ['--env', 'level_based_foraging'],
            'the recorded observations have 13 values, a level_based_foraging',
        ),
    ],
)
def test_bad_input_stops_with_one_line(tmp_path, capsys, monkeypatch, arguments, error):
    monkeypatch.setenv('PATH', str(tmp_path))  # no ffmpeg, whatever the machine has
    bag = write_bag(tmp_path / 'bag', records(rollout_batches('speaker_listener', 2, 30, seed=0)))
    assert main(['render', str(bag), *(a.format(tmp=tmp_path) for a in arguments)]) == 2
    assert capsys.readouterr().err.startswith(f'liom render: error: {error.format(tmp=tmp_path)}')
    assert not list(tmp_path.glob('*.gif')) + list(tmp_path.glob('*.png'))
