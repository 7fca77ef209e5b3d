"""Compare evolution strategies on one budget.

    python -m experiments.compare_strategies                     # 4 strategies x 5 seeds x 100 generations
    python -m experiments.compare_strategies --runs 2 --generations 5 --benchmark-settings 20 --out results/tiny
    python -m experiments.compare_strategies -- --difficulties 0.25,0.52  # extra flags for every evolution

Every strategy evolves the paper's network on the same task (by default the paper's:
rho* = 0.25, 3 patterns and their inverses, 200 s, min fitness) with the same
population, the same number of generations, hence the same number of fitness
evaluations, and the same seeds; the runs of one evolution are the seeds, and seed s
of every strategy starts from the same U[-0.5, 0.5] population (a distribution-based
strategy centres its search on that population's best genome). Otherwise each
algorithm keeps its documented defaults (Open_ES_Adam: evosax's Open_ES with Adam at
learning rate 0.01).

Writes into --out: <strategy>/ (a normal experiments.evolve folder, resumable; with
benchmark/ of its best networks next to VM, MR and HC2 when --benchmark-settings > 0),
strategies.csv and strategies.md (evaluations to reach best F >= --threshold, and to
sustain it over 10 generations, final best F, and the benchmark counts) and curves.png/pdf (best F per generation, median and
range over seeds). A re-run continues unfinished evolutions and skips finished ones.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from cdmjax import io
from cdmjax.commands._flags import HelpFormatter, renamed
from cdmjax.analysis import strategies as strat
from cdmjax.config import validate_difficulty, validate_duration
from cdmjax.evolution.individuals import FILENAME, is_network, network_key

DEFAULT_STRATEGIES = "paper_ga,SimpleGA,CMA_ES,Open_ES_Adam"


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax compare_strategies`."""
    p = argparse.ArgumentParser(prog="cdmjax compare_strategies", description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("--strategies", default=DEFAULT_STRATEGIES,
                   help=f"comma-separated strategy names of experiments.evolve (default {DEFAULT_STRATEGIES})")
    p.add_argument("--runs", type=int, default=5, help="independent runs per strategy, seeded from --seed (default 5)")
    renamed(p, "--seeds", "--runs", type=int)
    p.add_argument("--generations", type=int, default=100, help="generations, the initial one included (default 100)")
    p.add_argument("--population", type=int, default=50, help="genomes per generation (default 50)")
    p.add_argument("--patterns", type=int, default=3, help="evaluation patterns, each also inverted (default 3)")
    p.add_argument("--seed", type=int, default=0, help="root seed (default 0)")
    p.add_argument("--threshold", type=float, default=strat.THRESHOLD,
                   help=f"best F to reach (default {strat.THRESHOLD:g})")
    p.add_argument("--benchmark-settings", type=int, default=300,
                   help="settings per benchmark cell of each strategy's best networks (default 300; 0: none)")
    p.add_argument("--benchmark-difficulties", default="0.25,0.52,0.67,0.82",
                   help="rho* of that benchmark (default the paper's four)")
    p.add_argument("--benchmark-duration", type=float, default=400.0,
                   help="seconds per benchmark run (default 400, the paper's)")
    p.add_argument("--out", default="results/strategies", help="output folder (default results/strategies)")
    return p


def parse_args(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    args = parser().parse_args(argv)
    args.extra = extra
    return args


def evolve_args(args, name: str) -> list[str]:
    return ["--runs", str(args.runs), "--generations", str(args.generations), "--population",
            str(args.population), "--patterns", str(args.patterns), "--seed", str(args.seed),
            "--strategy", name, "--out", str(Path(args.out) / name), *args.extra]


def evolve_preset(args) -> str:
    """The preset the strategies evolve under (a --preset among the evolve flags after --,
    else evolve's default): the benchmark of their networks runs under it too."""
    from cdmjax.commands import evolve
    return evolve.parse_args(evolve_args(args, "paper_ga")).preset


def check(args) -> list[str]:
    """Every strategy's setup, checked before any compute; returns the strategy names."""
    from cdmjax.commands import evolve
    from cdmjax.evolution.loop import strategy_names

    names = [s.strip() for s in args.strategies.split(",") if s.strip()]
    if not names:
        raise ValueError("no strategy given")
    if len(set(names)) != len(names):
        raise ValueError(f"a strategy is named twice: {names}")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if not 0 < args.threshold <= 1:
        raise ValueError(f"--threshold must lie in (0, 1], got {args.threshold}")
    if args.benchmark_settings < 0:
        raise ValueError(f"--benchmark-settings must be >= 0, got {args.benchmark_settings}")
    for x in args.benchmark_difficulties.split(","):
        validate_difficulty(float(x))
    validate_duration(args.benchmark_duration)
    for name in names:
        if name not in strategy_names():
            raise ValueError(f"unknown strategy {name!r}; known: {', '.join(strategy_names())}")
        evolve.setup_from_args(evolve.parse_args(evolve_args(args, name))).validate()
    io.check_out_folder(Path(args.out))
    return names


def finished(folder: Path, generations: int) -> bool:
    log = folder / "log.csv"
    if not (folder / FILENAME).exists() or not log.exists():
        return False
    return max(int(r["generation"]) for r in io.read_csv(log)) >= generations


def benchmark_counts(folder: Path) -> dict:
    """Per difficulty: networks more accurate than VM and MR in both colours, networks
    with E_N within 1 point of HC2's or above in both colours, the median colour bias."""
    per_rho = {float(r["rho"]): r for r in io.read_csv(folder / "evolved_vs_rules.csv")}
    summary = {(r["mechanism"], r["dominant"], float(r["rho"])): float(r["exit_probability"])
               for r in io.read_csv(folder / "summary.csv")}
    nets = sorted({m for m, _, _ in summary if is_network(m)}, key=network_key)
    out = {}
    for rho, r in per_rho.items():
        hc2_ok = sum(all(summary[(n, d, rho)] >= summary[("hc2", d, rho)] - 0.01 for d in ("White", "Black"))
                     for n in nets)
        out[rho] = dict(networks=int(r["networks"]), more_accurate=int(r["more_accurate_both_colours"]),
                        at_least_hc2=int(hc2_ok), median_colour_bias=float(r["median_colour_bias"]))
    return out


def markdown(rows: list[dict], bench: dict, args, best: str | None) -> str:
    lines = ["# Evolution strategies on one budget", "",
             f"{rows[0]['seeds']} seeds x {rows[0]['generations']} generations x {rows[0]['population']} genomes "
             f"= {rows[0]['evaluations']} fitness evaluations per seed for every strategy (task: experiments.evolve "
             f"defaults{' + ' + ' '.join(args.extra) if args.extra else ''}, --patterns {args.patterns}). "
             f"Evaluations to reach: the genomes evaluated up to the first generation whose best F >= "
             f"{args.threshold:g}; to sustain: up to the first generation at which the mean best F of the last "
             f"10 generations >= {args.threshold:g} (every generation meets new evaluation worlds, so one lucky "
             f"generation reaches it; the initial generation, shared by all strategies, counts). Median over "
             f"seeds (min-max); never when half of them or more never did.", "",
             "| strategy | seeds reaching F >= %g | evaluations to reach | seeds sustaining it | evaluations to "
             "sustain | best F, last generation (median) | best F, mean of the last 10 (median) |" % args.threshold,
             "|---|---|---|---|---|---|---|"]

    def cell(r, what):
        med, lo, hi = (r[f"{k}_evaluations_to_{what}"] for k in ("median", "min", "max"))
        if not np.isfinite(med):
            return "never" if not np.isfinite(lo) else f"never ({lo:.0f}-never)"
        return f"{med:.0f} ({lo:.0f}-{hi:.0f})" if np.isfinite(hi) else f"{med:.0f} ({lo:.0f}-never)"

    for r in rows:
        lines.append(f"| {r['strategy']} | {r['reached']} / {r['seeds']} | {cell(r, 'reach')} | "
                     f"{r['sustained']} / {r['seeds']} | {cell(r, 'sustain')} | {r['final_best_median']:.3f} | {r['tail_best_median']:.3f} |")
    lines += ["", f"Fewest evaluations to reach best F >= {args.threshold:g}: **{best[0] or 'none reached it'}**; "
                  f"to sustain it: **{best[1] or 'none sustained it'}**."]
    if bench:
        rhos = sorted({rho for b in bench.values() for rho in b})
        lines += ["", f"## Their best networks in the benchmark ({args.benchmark_settings} settings per cell)", "",
                  "Per difficulty: networks more accurate than VM and MR in both colours / with E_N at least "
                  "HC2's minus 1 point in both colours / median colour bias |E_N White - E_N Black|.", "",
                  "| strategy | " + " | ".join(f"rho* {r:g}" for r in rhos) + " |",
                  "|---|" + "---|" * len(rhos)]
        for name, b in bench.items():
            cells = [f"{b[r]['more_accurate']} / {b[r]['at_least_hc2']} of {b[r]['networks']}; "
                     f"{100 * b[r]['median_colour_bias']:.1f} pt" for r in rhos]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        names = check(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from cdmjax.commands import benchmark, evolve

    out = Path(args.out)
    io.atomic_write_json(out / "comparison.json", dict(
        strategies=names, seeds=args.runs, generations=args.generations, population=args.population,
        patterns=args.patterns, seed=args.seed, threshold=args.threshold, extra=args.extra,
        benchmark_settings=args.benchmark_settings, benchmark_difficulties=args.benchmark_difficulties,
        benchmark_duration=args.benchmark_duration))
    for name in names:
        folder = out / name
        if finished(folder, args.generations):
            print(f"{name}: finished earlier", file=sys.stderr)
        else:
            t0 = time.time()
            resume = ["--resume"] if (folder / "checkpoint.npz").exists() else []
            if evolve.main(evolve_args(args, name) + resume) != 0:
                return 2
            print(f"{name}: evolved in {time.time() - t0:.0f} s", file=sys.stderr)
        if args.benchmark_settings:
            code = benchmark.main(["--mechanisms", "vm,mr,hc2", "--evolved", str(folder / FILENAME),
                                   "--preset", evolve_preset(args),
                                   "--settings", str(args.benchmark_settings), "--duration", str(args.benchmark_duration),
                                   "--difficulties",
                                   args.benchmark_difficulties, "--out", str(folder / "benchmark")])
            if code != 0:
                return 2

    curves, rows, bench = {}, [], {}
    for name in names:
        best = strat.best_matrix(io.read_csv(out / name / "log.csv"))[:, :args.generations]
        curves[name] = best
        rows.append(strat.summary_row(name, best, args.population, args.threshold))
        if args.benchmark_settings:
            bench[name] = benchmark_counts(out / name / "benchmark")
    best_name = (strat.fewest_evaluations(rows, "reach"), strat.fewest_evaluations(rows, "sustain"))
    io.atomic_write_csv(out / "strategies.csv", rows)
    io.atomic_write_text(out / "strategies.md", markdown(rows, bench, args, best_name))
    if bench:
        io.atomic_write_json(out / "benchmark_counts.json", {n: {str(k): v for k, v in b.items()}
                                                             for n, b in bench.items()})
    strat.curves_figure(curves, args.population, out / "curves", args.threshold)
    print((out / "strategies.md").read_text())
    print(json.dumps({"fewest_evaluations_to_reach": best_name[0], "fewest_evaluations_to_sustain": best_name[1]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
