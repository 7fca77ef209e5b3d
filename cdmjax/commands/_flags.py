"""Flag spellings of 0.1.0 that were renamed: still accepted, with a warning, until 0.2.0.

One name and one type per concept across the commands: a plural flag takes a comma-separated
list (`--difficulties 0.25,0.52`, `--dominants White,Black`, `--mechanisms vm,hc2`), its
singular one value (`--difficulty 0.52`, `--dominant White`, `--mechanism hc2`); `--evolved`
is an evolution's folder (or its best_individuals.json) that a command reads; `--network` a
network kind (ann, ann_table, ...); `--out` what a command writes.
"""

from __future__ import annotations

import argparse
import sys

REMOVED_IN = "0.2.0"


class Renamed(argparse.Action):
    """An old spelling: warns on stderr, then stores its value where the current flag does."""

    def __init__(self, option_strings, dest, current: str, convert=None, **kwargs):
        super().__init__(option_strings, dest, help=argparse.SUPPRESS, **kwargs)
        self.current, self.convert = current, convert

    def __call__(self, parser, namespace, values, option_string=None):
        print(f"warning: {option_string} is deprecated and will be removed in {REMOVED_IN}; use {self.current}",
              file=sys.stderr)
        setattr(namespace, self.dest, values if self.convert is None else self.convert(values))


def renamed(parser: argparse.ArgumentParser, old: str, current: str, type=None, convert=None) -> None:
    """Accept `old` (hidden from --help) as a deprecated spelling of the flag `current`."""
    parser.add_argument(old, action=Renamed, dest=current.lstrip("-").replace("-", "_"), current=current,
                        type=type, convert=convert)


def renamed_flags(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """(old, current) of every deprecated spelling a parser accepts."""
    return [(a.option_strings[0], a.current) for a in parser._actions if isinstance(a, Renamed)]
