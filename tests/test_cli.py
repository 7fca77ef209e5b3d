"""The `cdmjax` command dispatches to the experiment commands."""

import pkgutil
from pathlib import Path

import experiments
from cdmjax import cli


def test_every_experiment_command_is_a_subcommand_and_grouped_once():
    modules = {m.name for m in pkgutil.iter_modules([str(Path(experiments.__file__).parent)])}
    assert set(cli.USER_COMMANDS) | set(cli.MAINTAINER_COMMANDS) == modules
    assert not set(cli.USER_COMMANDS) & set(cli.MAINTAINER_COMMANDS)


def test_help_lists_the_groups_and_bad_input_is_refused(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.index("benchmark") < out.index("maintainer tools:") < out.index("gpu_check")
    assert cli.main([]) == 2
    assert cli.main(["no-such-command"]) == 2
    assert "unknown command 'no-such-command'" in capsys.readouterr().err


def test_a_subcommand_runs_the_commands_main_with_its_arguments(capsys):
    assert cli.main(["fingerprint", "--list"]) == 0
    cases = capsys.readouterr().out.split()
    assert "outcome/hc2/paper/0.52" in cases and len(cases) == 78
    assert cli.main(["compare-logs", "/nonexistent/a", "/nonexistent/b"]) == 2  # dashes accepted, errors passed on
