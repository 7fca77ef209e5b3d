"""Whether two evolutions agree generation by generation: their log.csv fitness columns.

    python -m experiments.compare_logs docs/results/evolution docs/results/ann_table_check

Compares best, mean and min fitness of every run, generation by generation, over the
generations both logs hold, exactly (the logs store float32 values as written); prints
how many generations are identical and the first that is not. Exit 0 when every common
generation is identical, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cdmjax.commands._flags import HelpFormatter
from cdmjax import io

FIELDS = ("best_fitness", "mean_fitness", "min_fitness")


def by_generation(folder) -> dict[int, list[tuple]]:
    """{generation: [(run, best, mean, min), ...] in run order} of an evolution's log.csv."""
    path = Path(folder) / "log.csv"
    if not path.exists():
        raise FileNotFoundError(f"no log at {path}")
    out: dict[int, list[tuple]] = {}
    for r in io.read_csv(path):
        out.setdefault(int(r["generation"]), []).append((int(r["run"]), *(r[f] for f in FIELDS)))
    return {g: sorted(rows) for g, rows in out.items()}


def compare(a, b) -> dict:
    """Common generations, how many are identical, and the first that differs (None)."""
    la, lb = by_generation(a), by_generation(b)
    common = sorted(set(la) & set(lb))
    differ = [g for g in common if la[g] != lb[g]]
    return dict(common=len(common), identical=len(common) - len(differ), first_difference=differ[0] if differ else None,
                last_common=common[-1] if common else None)


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax compare_logs`."""
    ap = argparse.ArgumentParser(prog="cdmjax compare_logs", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("first", help="an evolution's folder (holding its log.csv)")
    ap.add_argument("second", help="the other evolution's folder")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        c = compare(args.first, args.second)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{c['identical']} of {c['common']} common generations identical (through generation {c['last_common']}); "
          f"first difference: {c['first_difference'] or 'none'}")
    return 0 if c["first_difference"] is None else 1


if __name__ == "__main__":
    sys.exit(main())
