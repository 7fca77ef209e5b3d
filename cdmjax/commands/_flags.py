"""What the commands' flags share: the --help formatter, the --evolved flag and its networks,
and the spellings of 0.1.0 that were renamed (still accepted, with a warning, until 0.2.0).

One name and one type per concept across the commands: a plural flag takes a comma-separated
list (`--difficulties 0.25,0.52`, `--dominants White,Black`, `--mechanisms vm,hc2`), its
singular one value (`--difficulty 0.52`, `--dominant White`, `--mechanism hc2`); `--evolved`
is an evolution's folder (or its best_individuals.json) that a command reads; `--network` a
network kind (ann, ann_table, ...); `--out` what a command writes. `--evolved` may be
repeated wherever it is taken: several evolutions' networks are then named by replicate
(s1-evo3: the seed of its setup; e0-evo3, by position, where two share a seed).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any, NamedTuple

REMOVED_IN = "0.2.0"


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Every command's --help: the description as written, each flag's default appended as
    "(default 400)" unless its help states it already or it has none (None, off, empty)."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text.lower() or _no_default(action.default) or not action.option_strings:
            return text
        return f"{text} (default {_shown(action.default)})"


def _no_default(value) -> bool:
    """Whether a flag's default means "not given" rather than a value worth showing."""
    return (value is None or value is False or value is argparse.SUPPRESS
            or (isinstance(value, (str, list, tuple)) and not value))


def _shown(value) -> str:
    """A default as --help shows it (400, not 400.0), escaped for argparse's %-formatting."""
    text = f"{value:g}" if isinstance(value, float) else str(value)
    return text.replace("%", "%%")


def add_evolved(parser: argparse.ArgumentParser, help: str) -> None:
    """The --evolved flag, repeatable: the paths of one or more evolutions, in the order given."""
    parser.add_argument("--evolved", action="append", default=[], help=help)


def add_import(parser: argparse.ArgumentParser) -> None:
    """The --import flag, repeatable: Python modules that register mechanisms or networks."""
    parser.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                        help="import this Python module first (repeatable), so that the mechanisms and networks "
                             "it registers can be named")


def import_modules(names) -> None:
    """Import each module of --import; ValueError naming the one that fails."""
    import importlib

    for name in names:
        try:
            importlib.import_module(name)
        except Exception as e:  # any failure of a user's module is the user's error message
            raise ValueError(f"--import {name}: {type(e).__name__}: {e}") from None


class Network(NamedTuple):
    """One evolved network of --evolved: its row name, network mechanism and genome."""

    name: str
    network: str
    genome: Any


def evolved_networks(paths) -> list[Network]:
    """Every network of the evolutions at `paths` (folders or best_individuals.json files),
    named as the benchmark names them: evo<run> for one evolution, <replicate>-evo<run> for
    several. Reads every file first, so that a missing one is a clear error before any compute."""
    import numpy as np

    from cdmjax.evolution.individuals import load_individuals, network_name, network_of, replicate_tags

    loaded = [(load_individuals(path), network_of(path)) for path in paths]
    return [Network(network_name(ind["run"], tag), network, np.asarray(ind["genome"], np.float32))
            for (individuals, network), tag in zip(loaded, replicate_tags(paths)) for ind in individuals]


class Renamed(argparse.Action):
    """An old spelling: warns on stderr, then stores its value where the current flag does
    (appends it, where the current flag is repeatable)."""

    def __init__(self, option_strings, dest, current: str, convert=None, append=False, **kwargs):
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.current, self.convert, self.append = current, convert, append

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"warning: {option_string} is deprecated and will be removed in {REMOVED_IN}; use {self.current}",
              file=sys.stderr)
        value = values if self.convert is None else self.convert(values)
        setattr(namespace, self.dest, [*(getattr(namespace, self.dest) or []), value] if self.append else value)


def renamed(parser: argparse.ArgumentParser, old: str, current: str, type=None, convert=None) -> None:
    """Accept `old` (hidden from --help) as a deprecated spelling of the flag `current`, which
    the parser already has."""
    append = isinstance(parser._option_string_actions.get(current), argparse._AppendAction)
    parser.add_argument(old, action=Renamed, dest=current.lstrip("-").replace("-", "_"), current=current,
                        type=type, convert=convert, append=append)


def renamed_flags(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """(old, current) of every deprecated spelling a parser accepts."""
    return [(a.option_strings[0], a.current) for a in parser._actions if isinstance(a, Renamed)]
