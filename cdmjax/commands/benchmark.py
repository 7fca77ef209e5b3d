"""Benchmark decision mechanisms on the paper's protocol (Table 1, Fig. 6).

    python -m experiments.benchmark                        # the paper's full protocol
    python -m experiments.benchmark --settings 100 --difficulties 0.25 --out results/quick

Writes into --out: raw/<cell>.npz (one per mechanism x rho x dominant, written
atomically; a re-run with the same protocol skips finished cells), runs.csv.gz (every
run), summary.csv, table1.md, table1.tex, mannwhitney.csv and fig6.png/pdf
(fig3.png/pdf too when evolved networks are given with --evolved, and, with HC2 among the
mechanisms, target.md/.csv: each network against the speed-accuracy target, HC2's E_N and T_N
with paired tests, and its colour bias).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules, renamed
from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.mechanisms import networks
from cdmjax.config import PRESET_HELP, preset_flag, validate_difficulty
from cdmjax.evolution.individuals import is_network, load_individuals, network_name, network_of, replicate_tags

DEFAULT_MECHANISMS = ",".join(benchmark.PAPER_MECHANISMS)


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax benchmark`."""
    p = argparse.ArgumentParser(prog="cdmjax benchmark", description=__doc__,
                                formatter_class=HelpFormatter)
    p.add_argument("--mechanisms", default=DEFAULT_MECHANISMS,
                   help=f"comma-separated registry names (default {DEFAULT_MECHANISMS}; "
                        f"known: {', '.join(mechanisms.names())}); evolved networks are added with --evolved")
    p.add_argument("--difficulties", default=",".join(map(str, benchmark.PAPER_DIFFICULTIES)),
                   help="comma-separated rho* values in (0, 1] (default: the paper's four)")
    d = benchmark.Protocol
    p.add_argument("--settings", type=int, default=d.settings, help=f"settings per cell (default {d.settings})")
    p.add_argument("--duration", type=float, default=d.duration, help=f"seconds per run (default {d.duration:g})")
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed of settings and runs (default {d.seed})")
    p.add_argument("--preset", default=d.preset, type=preset_flag, help=f"model preset (default {d.preset}): " + PRESET_HELP)
    p.add_argument("--evolved-runs", default="",
                   help="with --evolved: only these runs' networks, e.g. 2,4 (default: all)")
    p.add_argument("--evolved", action="append", default=None,
                   help="an evolution's folder (or its best_individuals.json): adds evo0..evoK and EVO rows; "
                        "repeat it for several evolutions, whose rows are then named by replicate (s1-evo3: the "
                        "seed of its setup) and EVO is the median over all of them")
    p.add_argument("--dominants", default="White,Black", help="comma-separated dominant colours (default White,Black)")
    renamed(p, "--dominant", "--dominants")
    p.add_argument("--independent-colours", action="store_true",
                   help="draw the Black cells' settings and run keys independently of the White ones "
                        "(default: Black mirrors White with the same keys, tested as paired samples)")
    p.add_argument("--batch-size", type=int, default=1000, help="runs per jitted call (default 1000)")
    add_import(p)
    p.add_argument("--out", default="results/benchmark", help="output folder (default results/benchmark)")
    return p


def parse_args(argv=None) -> argparse.Namespace:
    return parser().parse_args(argv)


def resolve(args):
    """Check every input before any compute; returns (mechanism entries, difficulties, protocol)."""
    import_modules(args.imports)
    protocol = benchmark.Protocol(settings=args.settings, duration=args.duration, seed=args.seed,
                                  preset=args.preset, independent_colours=args.independent_colours)
    rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
    if not rhos:
        raise ValueError("no difficulty given")
    dominants = [d.strip() for d in args.dominants.split(",") if d.strip()]
    for d in dominants:
        if d not in benchmark.DOMINANTS:
            raise ValueError(f"dominant colour must be White or Black, got {d!r}")
    if args.batch_size < 1:
        raise ValueError(f"--batch-size must be >= 1, got {args.batch_size}")
    entries = []  # (row name, Mechanism, params)
    for name in [m.strip() for m in args.mechanisms.split(",") if m.strip()]:
        mech = mechanisms.get(name)
        if networks.evolvable(mech.name):
            raise ValueError(f"{name!r} is a network and needs genomes: pass evolved networks with --evolved PATH")
        entries.append((name, mech, None))
    if args.evolved_runs and not args.evolved:
        raise ValueError("--evolved-runs needs --evolved")
    for path, tag in zip(args.evolved or [], replicate_tags(args.evolved or [])):
        individuals = load_individuals(path)
        network = mechanisms.get(network_of(path))
        if args.evolved_runs:
            try:
                wanted = [int(x) for x in args.evolved_runs.split(",") if x.strip()]
            except ValueError:
                raise ValueError(f"--evolved-runs takes comma-separated run numbers, got {args.evolved_runs!r}") from None
            have = {int(i["run"]) for i in individuals}
            missing = sorted(set(wanted) - have)
            if missing:
                raise ValueError(f"{path} holds no run {missing}; it holds runs {sorted(have)}")
            individuals = [i for i in individuals if int(i["run"]) in wanted]
        for ind in individuals:
            entries.append((network_name(ind["run"], tag), network, np.asarray(ind["genome"], np.float32)))
    if not entries:
        raise ValueError("no mechanism to benchmark")
    return entries, rhos, dominants, protocol


# Version of what a cell's runs mean; a results folder of another version is not reused.
# 2: early stop only on final outcomes.
RESULTS_VERSION = 2
RUNS = "runs.csv.gz"  # every run: mechanism, dominant, rho, setting, consensus_time, ...


def main(argv=None) -> int:
    args = parse_args(argv)
    try:
        entries, rhos, dominants, protocol = resolve(args)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    meta = dict(protocol.record(), results_version=RESULTS_VERSION)
    meta_path = out / "protocol.json"
    try:
        io.check_out_folder(out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except ValueError:
            old = "unreadable"
        if not (isinstance(old, dict) and old.get("results_version") == RESULTS_VERSION
                and protocol.matches({k: v for k, v in old.items() if k != "results_version"})):
            print(f"error: {out} holds results of another protocol, model or code version {old}; "
                  f"use another --out", file=sys.stderr)
            return 2
    io.atomic_write_json(meta_path, meta)

    cells = [(n, m, p, rho, d) for (n, m, p) in entries for rho in rhos for d in dominants]
    config = protocol.config
    start = time.time()
    computed_time, n_computed = 0.0, 0
    results = {}
    cache = benchmark.CellCache(out / "raw")
    for i, (name, mech, mparams, rho, dom) in enumerate(cells):
        try:
            cached = cache.get(name, rho, dom, mparams)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        if cached is not None:
            results[(name, dom, rho)] = cached
            print(f"[{i + 1}/{len(cells)}] {name} rho*={rho:g} {dom}: finished earlier, loaded", file=sys.stderr)
            continue
        t0 = time.time()
        res = benchmark.run_cell(mech, rho, dom, protocol, mech_params=mparams, batch_size=args.batch_size)
        dt = time.time() - t0
        steps = int(np.sum(res["steps"])) * config.n_robots
        computed_time += dt
        n_computed += 1
        cache.put(name, rho, dom, res, mparams)
        results[(name, dom, rho)] = res
        s = metrics.summarize(res["consensus_time"], res["exit"])
        left = len(cells) - i - 1
        eta = computed_time / n_computed * left
        print(f"[{i + 1}/{len(cells)}] {name} rho*={rho:g} {dom}: T_N={s['mean_consensus_time']:.1f} s "
              f"E_N={100 * s['exit_probability']:.1f}% | {dt:.1f} s, {steps / dt / 1e6:.1f} M robot-steps/s "
              f"| elapsed {time.time() - start:.0f} s, about {eta:.0f} s left", file=sys.stderr)

    write_outputs(out, results, [e[0] for e in entries], protocol)
    print(f"done in {time.time() - start:.0f} s; results in {out}", file=sys.stderr)
    print((out / "table1.md").read_text())
    return 0


def write_outputs(out: Path, results, names, protocol) -> None:
    """summary.csv, table1.md/.tex, mannwhitney.csv, runs.csv.gz and the figures."""
    from cdmjax.analysis import figures, tables

    rows = tables.summary_rows(results)
    io.atomic_write_csv(out / "summary.csv", rows)
    io.atomic_write_text(out / "table1.md", tables.table1_markdown(rows))
    io.atomic_write_text(out / "table1.tex", tables.table1_latex(rows))
    io.atomic_write_csv(out / "mannwhitney.csv",
                        metrics.pairwise_tests(results, paired_colours=not protocol.independent_colours))
    run_rows = []
    for (name, dom, rho), res in results.items():
        for j in range(len(res["exit"])):
            run_rows.append(dict(mechanism=name, dominant=dom, rho=rho, setting=j,
                                 consensus_time=float(res["consensus_time"][j]),
                                 consensus_opinion=int(res["consensus_opinion"][j]),
                                 correct_time=float(res["correct_time"][j]),
                                 exit=int(res["exit"][j])))
    io.atomic_write_csv(out / RUNS, run_rows)
    figures.fig6(rows, out / "fig6")
    if any(is_network(n) for n in names):
        figures.fig3(rows, out / "fig3")
        write_evolved_vs_rules(out, results)
        write_target(out, results)


def write_evolved_vs_rules(out: Path, cells) -> list[dict]:
    """evolved_vs_rules.md and .csv (per difficulty), evolved_networks.csv (per network) and
    evolved_replicates.csv (per replicate and pooled, with two-level intervals); returns
    the replicate rows."""
    from cdmjax.analysis import evolved

    replicates = evolved.replicate_rows(cells)
    io.atomic_write_text(out / "evolved_vs_rules.md", evolved.markdown(cells, replicates))
    io.atomic_write_csv(out / "evolved_vs_rules.csv", evolved.difficulty_rows(cells))
    io.atomic_write_csv(out / "evolved_networks.csv", evolved.network_rows(cells))
    io.atomic_write_csv(out / "evolved_replicates.csv", replicates)
    return replicates



def write_target(out: Path, cells) -> list[str]:
    """target.md and .csv (each network against the speed-accuracy target), when the cells hold
    HC2 and evolved networks; returns the paths written."""
    from cdmjax.analysis import target

    rows = target.rows(cells)
    if not rows:
        return []
    io.atomic_write_csv(out / "target.csv", rows)
    io.atomic_write_text(out / "target.md", target.markdown(rows))
    return [str(out / "target.csv"), str(out / "target.md")]


if __name__ == "__main__":
    sys.exit(main())
