"""``liom render``: episodes of one copy of a bag as an animation, and its mu(z) trajectories as a PNG.

The steps come from :func:`~liom_trainer.bag_steps.read_bag_steps` (the trainer's join of the bag),
one frame per step: the observation the agent acted on and the actions taken then, drawn by the
environment's :class:`~liom_trainer.scenes.Scene`. The animation is a GIF (matplotlib's
PillowWriter) or, where ffmpeg is installed, an MP4. The embedding figure draws the controlled
agent's mu(z_t) over the same episodes, one line per episode: the embedding itself when it has
one or two dimensions, else its first two principal components over the steps drawn.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from liom_trainer.bag_batches import SkippedRecords
from liom_trainer.bag_steps import BagSteps, read_bag_steps
from liom_trainer.projection import principal_components

if TYPE_CHECKING:
    from matplotlib.animation import AbstractMovieWriter

    from liom_trainer.scenes import Scene

# matplotlib is imported where a figure is drawn: it adds about half a second to every other
# ``liom`` command's start otherwise.

__all__ = [
    'DEFAULT_EPISODES',
    'RenderSummary',
    'add_parser',
    'choose_episodes',
    'movie_writer',
    'render_bag',
    'write_animation',
    'write_embedding_figure',
]

DEFAULT_EPISODES = 3
"""Episodes drawn when none are named: the copy's first ones in the bag."""
DPI = 80
"""Animation frames are 4.2 x 4.6 inches per panel at this resolution."""


def movie_writer(out: Path, fps: int) -> AbstractMovieWriter:
    """The writer for an animation file: GIF by PillowWriter, MP4 by ffmpeg.

    Raises:
        ValueError: ``out`` is neither ``.gif`` nor ``.mp4``, an MP4 is asked for without ffmpeg, or
            ``fps`` is not positive.
    """
    from matplotlib.animation import FFMpegWriter, PillowWriter

    if not fps > 0:
        msg = f'--fps must be positive, got {fps}'
        raise ValueError(msg)
    suffix = out.suffix.lower()
    if suffix == '.gif':
        return PillowWriter(fps=fps)
    if suffix == '.mp4':
        if not FFMpegWriter.isAvailable():
            msg = f'{out}: an MP4 needs ffmpeg, which is not on PATH; write a GIF instead (--out NAME.gif)'
            raise ValueError(msg)
        return FFMpegWriter(fps=fps)
    msg = f'{out}: an animation is written as .gif or .mp4, not {suffix or "a file without a suffix"}'
    raise ValueError(msg)


def choose_episodes(
    steps: BagSteps, arena: str | None, copy: int, episodes: Sequence[int] | None
) -> tuple[BagSteps, str, list[int]]:
    """The rows of ``episodes`` (default: the first :data:`DEFAULT_EPISODES`) of ``copy`` in ``arena``.

    ``arena`` may be left out when the steps are of one arena only. Returns the rows, the arena and
    the episodes, in the order drawn.

    Raises:
        ValueError: The arena is ambiguous or absent, or the copy or an episode has no steps.
    """
    arenas = sorted(set(steps.arena.tolist()))
    if arena is None:
        if len(arenas) != 1:
            held = ', '.join(arenas) or 'none'
            msg = f'the bag holds steps of {len(arenas)} arenas ({held}); choose one with --arena'
            raise ValueError(msg)
        arena = arenas[0]
    in_arena = steps.arena == arena
    if not in_arena.any():
        msg = f'the bag holds no steps of arena {arena} (arenas with steps: {", ".join(arenas) or "none"})'
        raise ValueError(msg)
    of_copy = in_arena & (steps.copy == copy)
    if not of_copy.any():
        copies = ', '.join(str(c) for c in np.unique(steps.copy[in_arena]).tolist())
        msg = f'arena {arena} has no steps of copy {copy} (copies with steps: {copies})'
        raise ValueError(msg)
    held = np.unique(steps.episode[of_copy]).tolist()
    chosen = held[:DEFAULT_EPISODES] if episodes is None else list(episodes)
    missing = [e for e in chosen if e not in held]
    if missing or not chosen:
        shown = ', '.join(str(e) for e in held[:20]) + (', ...' if len(held) > 20 else '')
        msg = f'copy {copy} of {arena} has no steps of episode {missing or chosen} (it has: {shown})'
        raise ValueError(msg)
    rows = np.concatenate([np.flatnonzero(of_copy & (steps.episode == e)) for e in chosen])
    return steps.select(rows), arena, chosen


def _episodes(steps: BagSteps) -> list[BagSteps]:
    """The rows of each episode, in the order the episodes first appear."""
    seen = list(dict.fromkeys(steps.episode.tolist()))
    return [steps.select(steps.episode == episode) for episode in seen]


def write_animation(steps: BagSteps, scene: Scene, out: Path, fps: int) -> int:
    """One frame per row of ``steps`` (whole episodes of one copy), drawn by ``scene``; the frame count."""
    from matplotlib.figure import Figure

    writer = movie_writer(out, fps)
    panels = scene.panels(steps)
    figure = Figure(figsize=(4.2 * panels, 4.6), dpi=DPI, layout='constrained')
    axes = list(figure.subplots(1, panels, squeeze=False)[0])
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = 0
    with writer.saving(figure, str(out), DPI):
        for episode in _episodes(steps):
            for index in range(len(episode)):
                for panel in axes:
                    panel.clear()
                scene.draw(axes, episode, index)
                writer.grab_frame()
                if not frames:
                    # Every frame has the same panels, labels and title lines: the layout the
                    # first one got fits them all, and solving it again took a third of each frame.
                    figure.set_layout_engine('none')
                frames += 1
    return frames


def write_embedding_figure(steps: BagSteps, out: Path) -> str:
    """mu(z_t) of the rows that have it, one line per episode, as a PNG; says what the axes are.

    Raises:
        ValueError: No row has an embedding.
    """
    from matplotlib.figure import Figure

    rows = steps.select(steps.has_embedding)
    if not len(rows):
        msg = 'the steps drawn have no embedding (a NOM agent has none, or agent/embedding was not recorded)'
        raise ValueError(msg)
    width = rows.embedding_mean.shape[1]
    if width == 1:
        coordinates = np.stack([rows.step.astype(np.float64), rows.embedding_mean[:, 0]], axis=1)
        labels, what = ('step t', 'mu(z)'), 'mu(z) (1 dimension) against t'
    elif width == 2:
        coordinates = rows.embedding_mean.astype(np.float64)
        labels, what = ('mu(z)[0]', 'mu(z)[1]'), 'mu(z) (2 dimensions)'
    else:
        projection = principal_components(rows.embedding_mean)
        coordinates = projection.apply(rows.embedding_mean)
        labels = (projection.axis_label(0), projection.axis_label(1))
        what = f'the first two principal components of mu(z) ({width} dimensions) over these steps'
    figure = Figure(figsize=(5.6, 4.6), dpi=100, layout='constrained')
    axes = figure.subplots()
    for episode in dict.fromkeys(rows.episode.tolist()):
        mine = rows.episode == episode
        points = coordinates[mine]
        opponent = f' (opponent {rows.opponent_id[mine][0]})' if rows.has_opponent_id[mine][0] else ''
        (line,) = axes.plot(points[:, 0], points[:, 1], linewidth=1.2, label=f'episode {episode}{opponent}')
        axes.plot(points[:1, 0], points[:1, 1], 'o', color=line.get_color(), markersize=6)
        axes.plot(points[-1:, 0], points[-1:, 1], 's', color=line.get_color(), markersize=6)
    axes.set_xlabel(labels[0])
    axes.set_ylabel(labels[1])
    axes.set_title(
        f'mu(z) of {rows.arena[0]} copy {rows.copy[0]}, {len(rows)} steps\n'
        'circle: first step of an episode, square: its last',
        fontsize=9,
    )
    axes.legend(fontsize=8)
    axes.grid(True, linewidth=0.3)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out)
    return what


@dataclass(frozen=True)
class RenderSummary:
    """What ``liom render`` drew."""

    arena: str
    copy: int
    episodes: list[int]
    environment: str
    animation: Path
    frames: int
    embedding: Path | None
    embedding_note: str
    """What the embedding figure's axes are, or why there is none."""


def _environment(steps: BagSteps, given: str | None, arena: str) -> str:
    if given is not None:
        return given
    sets = sorted(set(steps.opponent_set[steps.has_opponent_id].tolist()))
    if len(sets) != 1:
        found = f'it names {", ".join(sets)}' if sets else 'it holds no opponent/episode messages for them'
        msg = f'the bag does not say which one environment {arena} runs ({found}); name it with --env'
        raise ValueError(msg)
    return str(sets[0])


def render_bag(
    bag: Path,
    out: Path,
    embedding_out: Path,
    arena: str | None = None,
    copy: int = 0,
    episodes: Sequence[int] | None = None,
    environment: str | None = None,
    fps: int = 4,
    skipped: SkippedRecords | None = None,
) -> RenderSummary:
    """Draw ``episodes`` of ``copy`` of ``bag`` into the animation ``out`` and the PNG ``embedding_out``.

    The environment is the one the bag's opponent/episode messages name, unless ``environment`` is
    given. Without recorded embeddings no PNG is written (the summary says why).

    Raises:
        ValueError: Bad output file or fps, no such bag, arena, copy or episode, an environment no
            scene draws, or observations of another width than the environment's.
    """
    from liom_trainer.scenes import scene_for

    movie_writer(out, fps)  # a bad file name fails before the bag is read
    steps = read_bag_steps(bag, skipped, None if arena is None else [arena])
    chosen, arena, episode_list = choose_episodes(steps, arena, copy, episodes)
    name = _environment(chosen, environment, arena)
    scene = scene_for(name, chosen.observation.shape[1])
    frames = write_animation(chosen, scene, out, fps)
    try:
        note = write_embedding_figure(chosen, embedding_out)
        written: Path | None = embedding_out
    except ValueError as error:
        note, written = f'no embedding figure: {error}', None
    return RenderSummary(arena, copy, episode_list, name, out, frames, written, note)


def _default_stem(bag: Path, arena: str | None, copy: int) -> Path:
    where = '' if arena is None else '_' + arena.strip('/').replace('/', '_')
    return bag.with_name(f'{bag.name}{where}_copy{copy}')


def _run(arguments: argparse.Namespace) -> int:
    stem = _default_stem(arguments.bag, arguments.arena, arguments.copy)
    out: Path = arguments.out or stem.with_name(stem.name + '.gif')
    embedding_out: Path = arguments.embedding_out or out.with_name(out.stem + '_embedding.png')
    skipped = SkippedRecords()
    summary = render_bag(
        arguments.bag,
        out,
        embedding_out,
        arguments.arena,
        arguments.copy,
        arguments.episodes,
        arguments.env,
        arguments.fps,
        skipped,
    )
    episodes = ('episode ' if len(summary.episodes) == 1 else 'episodes ') + ', '.join(
        str(e) for e in summary.episodes
    )
    print(
        f'wrote {summary.animation}: {summary.frames} frames, {episodes} of copy {summary.copy} '
        f'in {summary.arena} ({summary.environment})'
    )
    if summary.embedding is not None:
        print(f'wrote {summary.embedding}: {summary.embedding_note}')
    else:
        print(summary.embedding_note)
    if skipped.total:
        print(skipped.report('the bag holds but cannot be drawn'))
    return 0


def add_parser(commands: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Register ``liom render``."""
    parser = commands.add_parser(
        'render', help="animate episodes of one copy of a bag, and plot its agent's mu(z) trajectories"
    )
    parser.add_argument('bag', type=Path, help='the bag directory')
    parser.add_argument(
        '--arena', default=None, help='arena namespace, e.g. /arena_0 (default: the only one)'
    )
    parser.add_argument('--copy', type=int, default=0, help='environment copy inside the arena (default: 0)')
    parser.add_argument(
        '--episodes',
        type=int,
        nargs='+',
        default=None,
        help=f"the copy's episode counters to draw (default: its first {DEFAULT_EPISODES} in the bag)",
    )
    parser.add_argument(
        '--out', type=Path, default=None, help='animation, .gif or .mp4 (default: BAG_<arena>_copy<K>.gif)'
    )
    parser.add_argument(
        '--embedding-out',
        type=Path,
        default=None,
        help='embedding figure, PNG (default: the animation name + _embedding.png)',
    )
    parser.add_argument(
        '--env', default=None, help="the bag's environment (default: the one its opponent/episode names)"
    )
    parser.add_argument('--fps', type=int, default=4, help='animation frames per second (default: 4)')
    parser.set_defaults(run=_run)
