import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from tests.conftest import REPO

# The workspace build is bounded by its own 900 s timeout (below); the suite's 300 s hang guard
# would cut it first on a loaded machine (it took 300+ s beside two trainings), so this file's is
# above the build's.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]

VENV = Path(sys.prefix)
EXECUTABLES = {
    'liom_env_node': ['env_node', 'liom-env-benchmark'],
    'liom_agent_node': ['agent_node'],
    'liom_trainer': ['trainer_node', 'recorder_node', 'liom-run', 'liom'],
}


@pytest.fixture(scope='module')
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A colcon workspace holding a copy of src/, built as on a full ROS 2 install."""
    ws = tmp_path_factory.mktemp('ws')
    shutil.copytree(REPO / 'src', ws / 'src', ignore=shutil.ignore_patterns('__pycache__', '*.egg-info'))
    env = {
        **os.environ,
        'PATH': f'{VENV / "bin"}:{os.environ["PATH"]}',
        'AMENT_PREFIX_PATH': str(VENV),
        'CMAKE_PREFIX_PATH': str(VENV),
    }
    result = subprocess.run(
        [
            str(VENV / 'bin' / 'colcon'),
            'build',
            '--cmake-args',
            f'-DPython3_EXECUTABLE={VENV / "bin" / "python"}',
            '-DBUILD_TESTING=OFF',
        ],
        cwd=ws,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-5000:] + result.stderr[-5000:]
    return ws


@pytest.mark.parametrize('package', sorted(EXECUTABLES))
def test_colcon_installs_executables_where_ros2_run_finds_them(workspace, package):
    prefix = workspace / 'install' / package
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / package).is_file()
    assert (prefix / 'share' / package / 'package.xml').is_file()
    for executable in EXECUTABLES[package]:
        path = prefix / 'lib' / package / executable
        assert path.is_file(), path
        assert os.access(path, os.X_OK), path


def test_colcon_built_node_runs_from_the_workspace_install(workspace):
    install = workspace / 'install'
    script = (
        f'source {install}/setup.bash && '
        f'{VENV}/bin/python -c "import liom_env_node, liom_msgs.msg, liom_msgs_py; '
        f'print(liom_env_node.__file__); print(liom_msgs.msg.__file__); print(liom_msgs_py.__file__)" && '
        f'{install}/liom_env_node/lib/liom_env_node/env_node --ros-args -p copies:=0'
    )
    result = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=120, check=False)
    modules = result.stdout.splitlines()[:3]
    assert len(modules) == 3, result.stdout + result.stderr
    assert all(m.startswith(str(install)) for m in modules), modules
    assert result.returncode == 2, result.stdout + result.stderr
    assert "parameter 'copies' must be an integer in [1, 4096]" in result.stdout


def test_colcon_installs_the_trained_opponent_weights_and_parameter_files(workspace):
    install = workspace / 'install'
    script = (
        f'source {install}/setup.bash && {VENV}/bin/python -c "'
        'from liom_env_node.environments import builtin_environment; '
        'from liom_env_node.trained_policies import shipped_weights; '
        "print(shipped_weights('level_based_foraging_policies.npz')); "
        "print(len(builtin_environment('level_based_foraging').make_opponents())); "
        "print(len(builtin_environment('double_speaker_listener').make_opponents()))\""
    )
    result = subprocess.run(['bash', '-c', script], capture_output=True, text=True, timeout=120, check=False)
    assert result.returncode == 0, result.stdout + result.stderr
    path, foraging, navigators = result.stdout.splitlines()
    assert path.startswith(str(install)), path
    assert (foraging, navigators) == ('10', '10')
    for name in ('speaker_listener', 'double_speaker_listener', 'level_based_foraging'):
        assert (install / 'liom_env_node' / 'share' / 'liom_env_node' / 'config' / f'{name}.yaml').is_file()
