"""Two checkouts' kernels timed interleaved: the speed of a change as a ratio.

    git worktree add /tmp/base HEAD~1
    python -m experiments.compare_speed --baseline /tmp/base --rounds 3 -- --batches 4096 --populations 50

This machine's speed drifts by tens of per cent within an hour, so two figures taken
minutes apart cannot tell a 5 % lever from noise. Each round runs `python -m
experiments.throughput --json <arguments after -->` once in the baseline checkout and
once in this one (in alternating order), each a fresh process; per measurement row the
best rate over the rounds is kept, and the ratio new / baseline printed. --json prints
one object with every rate.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from cdmjax.commands._flags import HelpFormatter

HERE = Path(__file__).resolve().parents[2]  # this checkout


def run_throughput(tree: Path, args: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    r = subprocess.run([sys.executable, "-m", "experiments.throughput", "--json", *args], cwd=tree, env=env,
                       capture_output=True, text=True)
    if r.returncode:
        raise RuntimeError(f"throughput failed in {tree}:\n{r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def row_key(row: dict) -> str:
    return f"{row['kernel']} {row['mechanism']} batch {row['batch']}"


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax compare_speed`."""
    ap = argparse.ArgumentParser(prog="cdmjax compare_speed", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--baseline", required=True, help="the other checkout (e.g. a git worktree of the previous commit)")
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds (default 3)")
    ap.add_argument("--json", action="store_true", help="print one JSON object with every rate")
    ap.add_argument("throughput_args", nargs=argparse.REMAINDER, help="-- then experiments.throughput's arguments")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    base = Path(args.baseline).resolve()
    if not (base / "experiments" / "throughput.py").exists():
        print(f"error: {base} is not a cdmjax checkout (no experiments/throughput.py)", file=sys.stderr)
        return 2
    extra = [a for a in args.throughput_args if a != "--"]
    best: dict[str, dict[str, float]] = {"baseline": {}, "new": {}}
    cpu = None
    for r in range(args.rounds):
        order = [("baseline", base), ("new", HERE)] if r % 2 == 0 else [("new", HERE), ("baseline", base)]
        for name, tree in order:
            out = run_throughput(tree, extra)
            cpu = cpu or out.get("cpu")
            for row in out["rows"]:
                k = row_key(row)
                best[name][k] = max(best[name].get(k, 0.0), row["robot_steps_per_s"])
        print(f"round {r + 1}/{args.rounds} done", file=sys.stderr, flush=True)
    keys = [k for k in best["new"] if k in best["baseline"]]
    ratios = {k: best["new"][k] / best["baseline"][k] for k in keys}
    if args.json:
        print(json.dumps(dict(baseline=str(base), rounds=args.rounds, args=extra, cpu=cpu, best=best, ratio=ratios)))
    else:
        print(f"CPU: {cpu}")
        print(f"{'measurement':<34} {'baseline':>10} {'new':>10} {'ratio':>7}   (M robot-steps/s, best of {args.rounds})")
        for k in keys:
            print(f"{k:<34} {best['baseline'][k] / 1e6:10.2f} {best['new'][k] / 1e6:10.2f} {ratios[k]:7.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
