"""The `cdmjax` command dispatches to the commands; `python -m experiments.X` runs the same."""

import pkgutil
from pathlib import Path

import experiments
import cdmjax.commands
from cdmjax import cli
from cdmjax.commands import _flags


def test_every_experiment_command_is_a_subcommand_and_grouped_once():
    modules = {m.name for m in pkgutil.iter_modules([str(Path(cdmjax.commands.__file__).parent)])
               if not m.name.startswith("_")}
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


def test_the_checkouts_experiments_modules_are_the_commands_and_are_not_installed():
    import importlib

    checkout = {m.name for m in pkgutil.iter_modules([str(Path(experiments.__file__).parent)])}
    assert checkout == set(cli.USER_COMMANDS) | set(cli.MAINTAINER_COMMANDS)
    for name in checkout:
        assert importlib.import_module(f"experiments.{name}") is importlib.import_module(f"cdmjax.commands.{name}")
    import tomllib
    project = tomllib.loads((Path(__file__).parent.parent / "pyproject.toml").read_text())
    assert project["tool"]["setuptools"]["packages"]["find"]["include"] == ["cdmjax*"]  # the wheel: cdmjax alone
    assert project["tool"]["setuptools"]["package-data"]["cdmjax"] == ["data/*.csv"]  # with the paper's table


def _parsers():
    import importlib

    names = list(cli.USER_COMMANDS) + list(cli.MAINTAINER_COMMANDS)
    return {name: importlib.import_module(f"cdmjax.commands.{name}").parser() for name in names}


def test_a_flag_has_one_type_everywhere():
    """The same flag name takes the same kind of value in every command (a plural one a list)."""
    kinds = {}
    for name, parser in _parsers().items():
        for action in parser._actions:
            if isinstance(action, _flags.Renamed):  # an old spelling keeps its old type until 0.2.0
                continue
            for flag in action.option_strings:
                kind = (action.type, action.nargs, type(action).__name__ == "_StoreTrueAction")
                kinds.setdefault(flag, {}).setdefault(kind, []).append(name)
    mixed = {flag: k for flag, k in kinds.items() if len(k) > 1}
    assert not mixed, mixed
    assert "--rho" not in kinds and "--dominant" in kinds and kinds["--difficulty"].keys() == {(float, None, False)}


def test_renamed_flags_warn_mean_the_current_flag_and_are_listed_in_the_changelog(capsys):
    required = {"analyze": ["--evolved", "x"], "report": ["--results", "x"], "table_search": ["--out", "x"],
                "compare_speed": ["--baseline", "x"], "compare_logs": ["a", "b"], "launch": ["benchmark"]}
    changelog = (Path(__file__).parent.parent / "CHANGELOG.md").read_text()
    seen = 0
    for name, parser in _parsers().items():
        for old, current in _flags.renamed_flags(parser):
            value = ("0.5" if "difficult" in current else "2" if current == "--runs" else "evo3" if current == "--mechanism"
                     else "White")
            base = required.get(name, [])
            capsys.readouterr()
            assert vars(parser.parse_args(base + [old, value])) == vars(parser.parse_args(base + [current, value]))
            err = capsys.readouterr().err
            assert f"warning: {old} is deprecated and will be removed in 0.2.0; use {current}" in err
            assert old not in parser.format_help().replace(current, "")
            assert f"`{name} {old}` → `{current}`" in changelog, (name, old)
            seen += 1
    assert seen == 15
