"""Tests of liom_trainer.launch: the processes of each profile and their start order."""

from __future__ import annotations

from pathlib import Path

import pytest

from liom_trainer.launch import last_line, parse_launch, profile_commands, start_order, stop_order


def _parameters(argv: list[str]) -> dict[str, str]:
    values = argv[argv.index('--ros-args') + 1 :]
    return dict(values[i + 1].split(':=', 1) for i in range(0, len(values), 2) if values[i] == '-p')


def test_each_profile_starts_the_recorder_then_the_trainer_then_agents_then_env_nodes(tmp_path: Path) -> None:
    arguments = parse_launch(['record', '--train', '--arenas', '2', '--checkpoint', str(tmp_path / 'a.npz')])
    commands = profile_commands(arguments)
    assert start_order(commands) == ['recorder', 'trainer', 'agent0', 'agent1', 'env0', 'env1']
    env = _parameters(commands['env1'])
    assert env['wait_for_readers'] == '3'  # agent, trainer, recorder
    assert env['wait_for_privileged_readers'] == '2'  # LIOM's trainer, recorder
    assert env['seed'] == '1'


def test_each_profile_stops_env_nodes_then_agents_then_the_trainer_then_the_recorder(tmp_path: Path) -> None:
    arguments = parse_launch(['record', '--train', '--arenas', '2', '--checkpoint', str(tmp_path / 'a.npz')])
    stages = stop_order(profile_commands(arguments))
    assert stages == [['env0', 'env1'], ['agent0', 'agent1'], ['trainer'], ['recorder']]
    execute = stop_order(profile_commands(parse_launch(['execute', '--checkpoint', str(tmp_path / 'a.npz')])))
    assert execute == [['env0'], ['agent0']]


def test_execute_publishes_no_privileged_topic_and_paces_nothing(tmp_path: Path) -> None:
    commands = profile_commands(parse_launch(['execute', '--checkpoint', str(tmp_path / 'a.npz')]))
    assert start_order(commands) == ['agent0', 'env0']
    assert _parameters(commands['env0'])['publish_privileged'] == 'false'
    assert 'ticks_ahead' not in _parameters(commands['agent0'])


def test_training_paces_the_agents_exactly_unless_pipelined(tmp_path: Path) -> None:
    for extra, ticks in (([], '5'), (['--pipelined'], '10')):
        commands = profile_commands(parse_launch(['train', '--checkpoint', str(tmp_path / 'a.npz'), *extra]))
        assert _parameters(commands['agent0'])['ticks_ahead'] == ticks
        assert _parameters(commands['trainer'])['publish_every_updates'] == '1'


def test_the_trainer_gets_the_preset_and_its_initial_model_follows_it(tmp_path: Path) -> None:
    from liom_agent_node.agent_model import load_execution_checkpoint
    from liom_trainer.launch import initial_checkpoint

    arguments = parse_launch(['train', '--preset', 'authors', '--run-dir', str(tmp_path), '--method', 'nom'])
    assert _parameters(profile_commands(arguments)['trainer'])['preset'] == 'authors'
    model = load_execution_checkpoint(initial_checkpoint(arguments))
    # The authors keep torch's initialisation: non-zero biases (orthogonal init zeroes them).
    assert model.policy.head.bias.abs().sum() > 0
    default = load_execution_checkpoint(
        initial_checkpoint(parse_launch(['train', '--run-dir', str(tmp_path / 'd')]))
    )
    assert not default.policy.head.bias.any()


@pytest.mark.parametrize(
    ('profile', 'method', 'embedding_view'),
    [('execute', 'liom', None), ('train', 'liom', '2.5'), ('train', 'nom', None)],
)
def test_views_turn_on_every_arena_view_and_a_liom_trainers_embedding_view(
    tmp_path: Path, profile: str, method: str, embedding_view: str | None
) -> None:
    base = [profile, '--arenas', '2', '--method', method, '--checkpoint', str(tmp_path / 'a.npz')]
    commands = profile_commands(parse_launch([*base, '--views', '2.5']))
    assert [_parameters(commands[f'env{k}']).get('markers_hz') for k in (0, 1)] == ['2.5', '2.5']
    if profile == 'train':
        assert _parameters(commands['trainer']).get('embedding_view_hz') == embedding_view
        logged = profile_commands(parse_launch([*base, '--tensorboard', str(tmp_path / 'board')]))
        assert _parameters(logged['trainer'])['tensorboard_dir'] == str(tmp_path / 'board')
    quiet = profile_commands(parse_launch(base))
    assert all(
        'view' not in name and 'markers' not in name for c in quiet.values() for name in _parameters(c)
    )


@pytest.mark.parametrize(
    ('output', 'line'),
    [
        (
            '[INFO] loaded\nagent_node: bad configuration: parameter x\n\n',
            'agent_node: bad configuration: parameter x',
        ),
        ('', '(no output)'),
    ],
)
def test_a_node_without_a_summary_is_reported_by_its_last_line(output, line):
    assert last_line(output) == line


@pytest.fixture(scope='module')
def speaker_listener_checkpoint(tmp_path_factory) -> Path:
    """A LIOM execution checkpoint of speaker-listener (untrained)."""
    from liom_trainer.launch import initial_checkpoint

    return initial_checkpoint(parse_launch(['train', '--run-dir', str(tmp_path_factory.mktemp('initial'))]))


@pytest.mark.parametrize(
    ('argv', 'message'),
    [
        (['execute', '--env', 'speaker_listner'], "--env: unknown environment 'speaker_listner'"),
        (['execute', '--copies', '0'], '--copies must be at least 1, got 0'),
        (['execute', '--arenas', '0'], '--arenas must be at least 1, got 0'),
        (['execute', '--episodes', '-1'], '--episodes must be at least 0'),
        (
            ['execute', '--opponent-ids', '3', '12'],
            r'--opponent-ids: \[12\] do not exist; speaker_listener has opponents 0 to 9',
        ),
        (['execute', '--checkpoint', '{missing}'], r'--checkpoint .*absent.npz: no such file'),
        (['execute', '--checkpoint', '{corrupt}'], r'--checkpoint: .*corrupt.npz: not a readable checkpoint'),
        (
            ['execute', '--env', 'double_speaker_listener', '--checkpoint', '{good}'],
            r"is a 'liom' model of 'speaker_listener'; this launch has --env double_speaker_listener$",
        ),
        (
            ['train', '--method', 'nom', '--checkpoint', '{good}'],
            "is a 'liom' model of 'speaker_listener'; this launch has --env speaker_listener and "
            '--method nom',
        ),
        (['record'], 'record needs --checkpoint'),
        (['execute', '--domain', '300'], r'--domain: a ROS domain id is an integer in \[0, 232\]'),
        (['execute', '--respawn', '-1'], '--respawn and --respawn-delay must be >= 0'),
        (['execute', '--views', '-1'], r'--views must be >= 0 \(0: no views\), got -1.0'),
        (
            ['execute', '--env', 'liom_env_node.example_environment:signal_game', '--views', '5'],
            '--views: PettingZooVectorEnv has no arena view',
        ),
    ],
)
def test_a_launch_mistake_is_refused_in_one_line_before_any_node_starts(
    tmp_path, capsys, speaker_listener_checkpoint, argv, message
):
    import re

    from liom_trainer.cli import main

    (tmp_path / 'corrupt.npz').write_bytes(b'not an archive')
    paths = {
        '{missing}': str(tmp_path / 'absent.npz'),
        '{corrupt}': str(tmp_path / 'corrupt.npz'),
        '{good}': str(speaker_listener_checkpoint),
    }
    argv = [paths.get(a, a) for a in argv]
    if '--checkpoint' not in argv and argv[0] != 'record':
        argv += ['--checkpoint', str(speaker_listener_checkpoint)]
    logs = tmp_path / 'logs'
    assert main(['launch', *argv, '--log-dir', str(logs), '--run-dir', str(tmp_path / 'run')]) == 2
    error = capsys.readouterr().err.strip()
    assert error.count('\n') == 0, error
    assert error.startswith('liom launch: error: ')
    assert re.search(message, error), error
    assert not logs.exists()  # no node was started
