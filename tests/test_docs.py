"""Every command in README and the package READMEs, run as written (budgets made small).

The table below holds one entry per command of the documents' ``bash`` and ``python`` blocks, in
an order where each command finds what an earlier one made (the launch commands run the agent the
README's ``liom train`` trained). A command added to a document without an entry here, or an entry
whose command left the documents, fails ``test_every_documented_command_is_run``: README cannot
drift from the code. The only changes made to a command are the values of budget options
(``--steps``, ``--episodes``, ``--seconds``, ...) and, where it would write outside the test's
workspace, its output directory; each entry says which.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shlex
import subprocess
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from liom_trainer.bags import message_counts
from liom_trainer.launch import read_summaries

ROOT = Path(__file__).resolve().parents[1]
DOCUMENTS = (
    'README.md',
    'src/liom_env_node/README.md',
    'src/liom_msgs/README.md',
    'src/liom_trainer/README.md',
)
_FENCE = re.compile(r'^```(\w*)\n(.*?)^```', re.MULTILINE | re.DOTALL)


def documented_commands(text: str) -> list[str]:
    """The commands of a Markdown text: each ``bash`` line (comment cut), each ``python`` block."""
    commands = []
    for language, body in _FENCE.findall(text):
        if language == 'bash':
            for line in body.splitlines():
                command = re.sub(r'\s+#.*$', '', line).strip()
                if command:
                    commands.append(command)
        elif language == 'python':
            commands.append(body)
    return commands


def test_fenced_blocks_are_split_into_commands() -> None:
    text = 'x\n```bash\na --b 1   # why\n\nc\n```\n```\n$ output\n```\n```python\nimport os\n```\n'
    assert documented_commands(text) == ['a --b 1', 'c', 'import os\n']


def with_budget(command: str, **values: str) -> list[str]:
    """``command`` as an argument list, each ``--option`` in ``values`` given that value instead.

    An option the command does not have is appended. ``--ros-args -p name:=value`` parameters are
    matched by ``name`` (as ``p_name``).
    """
    argv = shlex.split(command)
    for name, value in values.items():
        if name.startswith('p_'):
            parameter = name[2:]
            index = next(i for i, a in enumerate(argv) if a.startswith(f'{parameter}:='))
            argv[index] = f'{parameter}:={value}'
            continue
        option = '--' + name.replace('_', '-')
        if option in argv:
            argv[argv.index(option) + 1] = value
        else:
            argv += [option, value]
    return argv


def test_with_budget_replaces_given_values_and_appends_missing_ones() -> None:
    assert with_budget('liom train --steps 5M --seed 0', steps='2000', out='x') == [
        'liom',
        'train',
        '--steps',
        '2000',
        '--seed',
        '0',
        '--out',
        'x',
    ]
    assert with_budget('run env_node --ros-args -p episodes:=100', p_episodes='4')[-1] == 'episodes:=4'


@dataclass(frozen=True)
class Workspace:
    """A user's working directory: the project's venv and committed results, fresh runs and bags."""

    path: Path
    env: dict[str, str] = field(default_factory=dict)

    def run(
        self, argv: list[str], timeout_s: float = 600, cwd: Path | None = None
    ) -> subprocess.CompletedProcess[str]:
        """Run ``argv`` here to its end and return what it printed."""
        return subprocess.run(
            argv,
            cwd=cwd or self.path,
            env=self.env,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            check=False,
        )

    def succeed(self, argv: list[str], timeout_s: float = 600) -> str:
        """Run ``argv`` here; fail with its output unless it exits 0; return its stdout."""
        done = self.run(argv, timeout_s)
        assert done.returncode == 0, (
            f'{shlex.join(argv)} exited {done.returncode}:\n{done.stdout}{done.stderr}'
        )
        return done.stdout


@pytest.fixture(scope='module')
def workspaces(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], Workspace]:
    """One workspace per document, shared by its entries (later commands use earlier ones' runs)."""
    made: dict[str, Workspace] = {}

    def workspace(document: str) -> Workspace:
        if document not in made:
            path = tmp_path_factory.mktemp('docs')
            (path / '.venv').symlink_to(ROOT / '.venv')
            (path / 'results').mkdir()
            for entry in (ROOT / 'results').iterdir():  # read-only inputs; what a command writes is new
                (path / 'results' / entry.name).symlink_to(entry)
            made[document] = Workspace(path, dict(os.environ))
        return made[document]

    return workspace


def last_step(run_dir: Path) -> int:
    """The training step of a run directory's last evaluation."""
    with (run_dir / 'evaluation.csv').open() as file:
        return int(list(csv.DictReader(file))[-1]['step'])


# --- README.md ---------------------------------------------------------------------------------


def main_and_test_scripts(ws: Workspace, commands: tuple[str, ...]) -> None:
    # These two run elsewhere, exactly so: CI is `bash scripts/test.sh`, and the main job test
    # runs `bash scripts/main.sh` with a small budget (running either here would nest the suite).
    main_job, tests = commands
    assert (ROOT / '.ci/run').read_text().splitlines()[-1] == f'exec {tests}'
    assert f"'{main_job.split()[1]}'" in (ROOT / 'tests/integration/test_main_job.py').read_text()


def agent_and_env_with_ros2_run(ws: Workspace, commands: tuple[str, ...]) -> None:
    # No `ros2` on the pip install; README's equivalent, `liom-run`, takes the same arguments.
    agent_command, env_command = (c.replace('ros2 run', '.venv/bin/liom-run', 1) for c in commands)
    agent = subprocess.Popen(
        shlex.split(agent_command),
        cwd=ws.path,
        env=ws.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        stdout = ws.succeed(with_budget(env_command, p_episodes='10'), timeout_s=300)
    finally:
        agent.send_signal(2)
        agent_output, _ = agent.communicate(timeout=60)
    (summary,) = (line for line in stdout.splitlines() if line.startswith('LIOM_ENV '))
    report = json.loads(summary.removeprefix('LIOM_ENV '))
    assert report['episodes'] >= 10, summary
    assert report['timeouts'] == 0, summary
    assert agent.returncode == 0, agent_output
    assert 'LIOM_AGENT ' in agent_output


def launch_profiles(ws: Workspace, commands: tuple[str, ...]) -> None:
    execute, record, train = commands
    nodes = read_summaries(ws.succeed(with_budget(execute, episodes='10'), timeout_s=300))
    assert nodes['env0']['summary']['episodes'] >= 10
    stdout = ws.succeed(with_budget(record, episodes='10'), timeout_s=300)
    (bag,) = (ws.path / 'bags').iterdir()
    assert f'liom launch record: outputs: bag bags/{bag.name}; logs ' in stdout
    counts = message_counts(bag)
    assert counts['/arena_0/agent/action'] == counts['/arena_0/opponent/observation'] > 0, stdout
    stdout = ws.succeed(with_budget(train, steps='2000'), timeout_s=600)
    trainer = read_summaries(stdout)['trainer']['summary']
    assert trainer['steps'] >= 2000, stdout
    assert (ws.path / 'runs/ros/checkpoint.npz').exists()
    assert 'liom launch train: outputs: model runs/ros/agent.npz (resumable checkpoint' in stdout


def environment_benchmark(ws: Workspace, commands: tuple[str, ...]) -> None:
    (command,) = commands
    stdout = ws.run(with_budget(command, seconds='0.2'), timeout_s=600).stdout
    assert stdout.splitlines()[-1] in ('target met', 'target missed'), stdout
    assert stdout.count('| speaker_listener |') >= 3, stdout


def training_commands(ws: Workspace, commands: tuple[str, ...]) -> None:
    train, train_paper, train_help, summary, curves, evaluate, analyse, report, bound, benchmark = commands
    ws.succeed(with_budget(train, steps='4000'))
    run = ws.path / 'runs/speaker_listener/liom/seed0'
    assert last_step(run) == 4000
    assert (run / 'agent.npz').exists()
    ws.succeed(with_budget(train_paper, steps='4000'))
    paper = json.loads((ws.path / 'runs/speaker_listener/nom/seed0/config.json').read_text())
    assert paper['preset'] == 'paper'
    assert '(default preset: ' in ws.succeed(shlex.split(train_help))
    table = ws.succeed(shlex.split(summary))
    assert 'liom_default' in table, table
    ws.succeed(shlex.split(curves))
    for suffix in ('csv', 'png', 'svg'):
        assert (ws.path / f'results/my_curves.{suffix}').stat().st_size > 0
    evaluated = ws.succeed(with_budget(evaluate, episodes='20'))
    assert '| liom | 4,000 | sampled | 20 |' in evaluated, evaluated
    assert '| liom | 4,000 | greedy | 20 |' in evaluated, evaluated
    per_opponent = [line for line in evaluated.splitlines() if 'seed0 | sampled |' in line]
    assert sum(int(line.split('|')[4]) for line in per_opponent) == 20, evaluated
    analysed = ws.succeed(with_budget(analyse, episodes='40'))
    assert 'speaker_listener liom: probe of private from mu(z_20)' in analysed, analysed
    for name in ('embeddings.csv', 'embeddings_probe.csv', 'embeddings.png'):
        assert (ws.path / f'results/my_analyses/speaker_listener_liom_{name}').stat().st_size > 0
    assert 'results/paper.md is up to date' in ws.succeed(shlex.split(report))
    bounds = ws.succeed(with_budget(bound, episodes='20'))
    assert '| mpe2 | squared |' in bounds, bounds
    assert '| mpe | squared |' in bounds, bounds
    # One row per default environment: the other methods and the PettingZoo path run the same
    # measurement, and test_curves_and_benchmark covers them.
    done = ws.run([*with_budget(benchmark, seconds='0.5', method='liom'), '--no-pettingzoo'], timeout_s=900)
    assert done.returncode in (0, 1), done.stdout + done.stderr
    assert 'each row its own process (3 rows)' in done.stdout, done.stdout
    assert done.stdout.splitlines()[-1] in ('targets met', 'targets missed'), done.stdout


def suite_selections(ws: Workspace, commands: tuple[str, ...]) -> None:
    # The selections only: running them would nest the suite in itself. Collected in one process
    # (LIOM_TEST_WORKERS=0): the workers would each collect the same set again.
    quick, ros, directory = commands
    ws = Workspace(ws.path, {**ws.env, 'LIOM_TEST_WORKERS': '0'})
    collected = {}
    for command, selected in (
        (quick, 'tests/liom_msgs_py/'),
        (ros, 'tests/integration/'),
        (directory, 'test_codec'),
    ):
        done = ws.run([*shlex.split(command), '--collect-only', '-q'], timeout_s=600, cwd=ROOT)
        assert done.returncode == 0, done.stdout + done.stderr
        assert selected in done.stdout, done.stdout
        collected[command] = done.stdout
    assert 'tests/integration/' not in collected[quick]


# --- the package READMEs -----------------------------------------------------------------------


def arena_example(ws: Workspace, commands: tuple[str, ...]) -> None:
    (code,) = commands
    ws.succeed(['.venv/bin/python', '-c', code + '\nassert step.result.reward.shape == (10,)\n'])


def own_environment_example(ws: Workspace, commands: tuple[str, ...]) -> None:
    # The block leaves out the ParallelEnv class it names: the example module's is that class.
    (code,) = commands
    check = (
        'from liom_env_node.example_environment import SignalGame\n'
        + code
        + '\nfrom liom_env_node.pettingzoo_vector import make_vector_env\n'
        'env = make_vector_env(signal_game(), copies=2, seed=0)\n'
        'assert len(signal_game().make_opponents().members) == 3\n'
    )
    ws.succeed(['.venv/bin/python', '-c', check])


def trainer_examples(ws: Workspace, commands: tuple[str, ...]) -> None:
    train, own_env, opponents_dsl, opponents_lbf = commands
    ws.succeed(with_budget(train, steps='4000'))
    assert last_step(ws.path / 'runs/speaker_listener/liom/seed0') == 4000
    ws.succeed(with_budget(own_env, steps='2000'))
    assert last_step(ws.path / 'runs/liom_env_node.example_environment_signal_game/liom/seed0') == 2000
    for command in (opponents_dsl, opponents_lbf):
        # --ship would overwrite the weights the package ships: left out. Every pair, briefly.
        argv = with_budget(command, steps='1000', eval_episodes='5', report_episodes='5')
        argv.remove('--ship')
        stdout = ws.succeed(argv, timeout_s=600)
        assert 'identical to the shipped weights' in stdout, stdout
        assert 'into liom_env_node' not in stdout  # nothing shipped


@dataclass(frozen=True)
class Documented:
    """Commands of one document, run together by ``check``.

    A ``bash`` command is named as written; a ``python`` block by a line of it (``block``).
    """

    document: str
    commands: tuple[str, ...]
    check: Callable[[Workspace, tuple[str, ...]], None]
    marks: tuple[pytest.MarkDecorator, ...] = (pytest.mark.slow,)
    block: str = ''

    def resolved(self) -> tuple[str, ...]:
        """The commands as the document has them (a ``python`` block in full)."""
        if not self.block:
            return self.commands
        text = (ROOT / self.document).read_text()
        (code,) = (c for c in documented_commands(text) if self.block in c.splitlines())
        return (code,)


RUNS = (
    Documented('README.md', ('bash scripts/main.sh', 'bash scripts/test.sh'), main_and_test_scripts, ()),
    Documented(
        'README.md',
        (
            '.venv/bin/liom train --env speaker_listener --method liom --seed 0 --steps 5M',
            '.venv/bin/liom train --preset paper --env speaker_listener --method nom --steps 200000',
            '.venv/bin/liom train --help',
            '.venv/bin/liom summary results/ablations/sl_presets/liom_default',
            '.venv/bin/liom curves --runs runs/speaker_listener --out results/my_curves',
            '.venv/bin/liom evaluate runs/speaker_listener/liom/seed0 --episodes 1000 '
            '--greedy --per-opponent',
            '.venv/bin/liom analyse embeddings runs/speaker_listener/liom/seed0 --out results/my_analyses',
            '.venv/bin/liom report --check',
            '.venv/bin/liom bound --episodes 1000',
            '.venv/bin/liom benchmark',
        ),
        training_commands,
    ),
    Documented(
        'README.md',
        (
            'ros2 run liom_agent_node agent_node --ros-args -r __ns:=/arena_0'
            ' -p checkpoint:=runs/speaker_listener/liom/seed0/agent.npz',
            'ros2 run liom_env_node env_node --ros-args -r __ns:=/arena_0 -p copies:=10 -p episodes:=100'
            ' -p publish_privileged:=false',
        ),
        agent_and_env_with_ros2_run,
        (pytest.mark.slow, pytest.mark.ros),
    ),
    Documented(
        'README.md',
        (
            '.venv/bin/liom launch execute --checkpoint runs/speaker_listener/liom/seed0/agent.npz'
            ' --episodes 100',
            '.venv/bin/liom launch record --checkpoint runs/speaker_listener/liom/seed0/agent.npz',
            '.venv/bin/liom launch train --steps 250000',
        ),
        launch_profiles,
        (pytest.mark.slow, pytest.mark.ros),
    ),
    Documented('README.md', ('.venv/bin/liom-env-benchmark',), environment_benchmark),
    Documented(
        'README.md',
        (
            'bash scripts/test.sh -m "not slow and not ros"',
            'bash scripts/test.sh -m ros',
            'bash scripts/test.sh tests/liom_msgs_py',
        ),
        suite_selections,
    ),
    Documented(
        'src/liom_env_node/README.md', (), arena_example, block='from liom_env_node.arena import Arena'
    ),
    Documented(
        'src/liom_env_node/README.md',
        (),
        own_environment_example,
        block='def signal_game() -> EnvironmentSpec:',
    ),
    Documented(
        'src/liom_trainer/README.md',
        (
            '.venv/bin/liom train --env speaker_listener --method liom --seed 0 --steps 2000000',
            '.venv/bin/liom train --env liom_env_node.example_environment:signal_game --method liom'
            ' --steps 200000',
            '.venv/bin/liom train-opponents --env double_speaker_listener --ship',
            '.venv/bin/liom train-opponents --env level_based_foraging --ship',
        ),
        trainer_examples,
    ),
)


def test_every_documented_command_is_run() -> None:
    for document in DOCUMENTS:
        documented = documented_commands((ROOT / document).read_text())
        run = [command for entry in RUNS if entry.document == document for command in entry.resolved()]
        assert sorted(run) == sorted(documented), f'{document}: the table and the document differ'


# Later commands use what earlier ones made (a README's training run, then its agent), so they
# run in order in one process: scripts/test.sh spreads the suite over workers file by file. The
# commands train and benchmark, so the hang guard is wider than the suite's 300 s (each command
# has its own time limit).
@pytest.mark.timeout(1800)
@pytest.mark.parametrize(
    'entry',
    [pytest.param(entry, marks=entry.marks, id=f'{entry.document}:{entry.check.__name__}') for entry in RUNS],
)
def test_documented_commands_work_as_written(
    entry: Documented, workspaces: Callable[[str], Workspace], request: pytest.FixtureRequest
) -> None:
    ws = workspaces(entry.document)
    if any(mark.name == 'ros' for mark in entry.marks):
        ws.env['ROS_DOMAIN_ID'] = str(request.getfixturevalue('ros_domain'))
    entry.check(ws, entry.resolved())
