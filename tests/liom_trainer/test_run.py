import pytest

from liom_trainer.run import executables, main


def test_executables_lists_each_packages_console_scripts():
    assert set(executables('liom_env_node')) == {'env_node', 'liom-env-benchmark'}
    assert {'trainer_node', 'recorder_node', 'liom-run', 'liom'} <= set(executables('liom_trainer'))


def test_unknown_executable_names_what_exists(capsys):
    assert main(['liom_env_node', 'no_such_node']) == 2
    err = capsys.readouterr().err
    assert (
        "no executable 'no_such_node' in package 'liom_env_node'; it has: env_node, liom-env-benchmark" in err
    )


def test_unknown_package_is_reported(capsys):
    assert main(['no_such_package', 'x']) == 2
    assert "package 'no_such_package' is not installed" in capsys.readouterr().err


@pytest.mark.parametrize(('argv', 'code'), [([], 2), (['--help'], 0)])
def test_usage(capsys, argv, code):
    assert main(argv) == code
    assert 'usage: liom-run' in capsys.readouterr().out
