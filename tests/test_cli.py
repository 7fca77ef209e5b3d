"""The `cdmjax` command dispatches to the commands; `python -m experiments.X` runs the same."""

import argparse
import re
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


def test_every_flag_has_help_and_every_command_shows_its_defaults():
    """Each command's --help explains every flag and shows the defaults (the shared formatter)."""
    problems = []
    for name, parser in _parsers().items():
        if parser.formatter_class is not _flags.HelpFormatter:
            problems.append(f"{name}: formatter {parser.formatter_class.__name__}, not _flags.HelpFormatter")
        shown = [a for a in parser._actions if not isinstance(a, argparse._HelpAction) and a.help != argparse.SUPPRESS]
        problems += [f"{name} {(a.option_strings or [a.dest])[0]}: no help" for a in shown
                     if not (a.help or "").strip()]
        formatter = parser._get_formatter()
        for a in shown:
            if not a.option_strings or _flags._no_default(a.default):
                continue
            # each flag's own line: its default appended by the formatter, or stated in its help
            text = " ".join(formatter._expand_help(a).split())
            value = _flags._shown(a.default).replace("%%", "%")
            stated = "default" in (a.help or "").lower()
            if not (stated or f"(default {value})" in text):
                problems.append(f"{name} {a.option_strings[0]}: --help does not show its default {value!r}: {text!r}")
            # a number stated by hand as the default is the default
            said = re.search(r"\(default:? ([-+]?[0-9][0-9.e+-]*)[),;]", a.help or "")
            if stated and said and isinstance(a.default, (int, float)) and float(said.group(1)) != float(a.default):
                problems.append(f"{name} {a.option_strings[0]}: --help says default {said.group(1)}, it is {a.default}")
    assert not problems, "\n".join(problems)


def test_the_formatter_appends_a_default_unless_the_help_states_it():
    parser = argparse.ArgumentParser(formatter_class=_flags.HelpFormatter)
    parser.add_argument("--duration", type=float, default=400.0, help="seconds per run")
    parser.add_argument("--settings", type=int, default=100, help="settings per cell (default 100)")
    parser.add_argument("--json", action="store_true", help="print JSON")
    text = " ".join(parser.format_help().split())
    assert "seconds per run (default 400)" in text and "(default 100)" in text and text.count("default") == 2


def test_evolved_is_repeatable_wherever_it_is_taken():
    """--evolved keeps every value given, in order, and one --evolved is still one evolution."""
    takers = {name: parser for name, parser in _parsers().items()
              if not isinstance(parser._option_string_actions.get("--evolved"), (_flags.Renamed, type(None)))}
    assert {"benchmark", "analyze", "population", "sweep", "front", "snapshots", "replay"} <= set(takers)
    for name, parser in takers.items():
        assert parser.parse_args(["--evolved", "a", "--evolved", "b"]).evolved == ["a", "b"], name
        assert parser.parse_args(["--evolved", "a"]).evolved == ["a"], name
    snapshots = takers["snapshots"]  # the old spelling adds to the list too
    assert snapshots.parse_args(["--evolved", "a", "--evolution", "b"]).evolved == ["a", "b"]


def _evolution(folder: Path, seed: int, runs=(0, 1), preset: str = "paper") -> Path:
    """An evolution's folder: best_individuals.json and one snapshot, run r's genome filled with 10 r + seed."""
    import numpy as np

    from cdmjax.evolution.individuals import save_individuals
    from cdmjax.mechanisms.network import N_GENES

    inds = [dict(run=r, fitness=1.0, genome=np.full(N_GENES, 10 * r + seed)) for r in runs]
    setup = {"setup": dict(seed=seed, network="ann", preset=preset)}
    save_individuals(folder / "best_individuals.json", inds, extra=setup)
    save_individuals(folder / "snapshots" / "best_gen0010.json", inds, extra=setup)
    return folder


def test_several_evolutions_networks_are_named_by_replicate_as_the_benchmark_names_them(tmp_path):
    a, b = _evolution(tmp_path / "a", seed=1), _evolution(tmp_path / "b", seed=2, runs=(3,))
    assert [n.name for n in _flags.evolved_networks([a])] == ["evo0", "evo1"]
    networks = _flags.evolved_networks([a, str(b / "best_individuals.json")])
    assert [n.name for n in networks] == ["s1-evo0", "s1-evo1", "s2-evo3"]
    assert float(networks[2].genome[0]) == 32 and networks[2].network == "ann"

    from cdmjax.commands import replay, snapshots, sweep

    evolved = sweep.evolved_paths(["none", str(a), str(b)])  # 'none', the old default, adds no evolution
    assert [e.name for e in sweep.sweep_rows(["vm"], evolved)] == ["vm", "s1-evo0", "s1-evo1", "s2-evo3"]
    assert [(e.tag, sorted(e.individuals)) for e in snapshots.evolutions([a, b])] == [("s1", [10]), ("s2", [10])]
    mech, genome = replay.evolved_network("s2-evo3", [str(a), str(b)])
    assert mech.name == "ann" and float(genome[0]) == 32


def test_a_missing_evolution_or_network_is_a_one_line_error_before_any_compute(tmp_path, capsys):
    from cdmjax.commands import replay, snapshots, sweep

    a, b = _evolution(tmp_path / "a", seed=1), _evolution(tmp_path / "b", seed=2, preset="argos")
    missing, out = str(tmp_path / "missing"), tmp_path / "out"
    cases = [(sweep.main, ["--evolved", str(a), "--evolved", missing], "no evolved individuals"),
             (snapshots.main, ["--evolved", str(a), "--evolved", missing], "no snapshots"),
             (snapshots.main, ["--evolved", str(a), "--evolved", str(b)], "different presets"),
             (replay.main, ["--evolved", str(a), "--evolved", missing, "--mechanism", "evo0"], "no evolved individuals"),
             (replay.main, ["--evolved", str(a), "--evolved", str(b), "--mechanism", "evo0"], "s1-evo0, s1-evo1, s2-evo0")]
    for main, argv, message in cases:
        assert main(argv + ["--out", str(out)]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.startswith("error: ") and err.count("\n") == 1, (argv, err)
    assert not out.exists()
