"""Throughput of the simulation kernels, side by side, and the projected time of the paper's protocol.

    python -m experiments.throughput                 # a table
    python -m experiments.throughput --json          # one JSON object (robot_steps_per_s = best)

Measures robot-steps per second of
- the benchmark kernel (a hand-coded rule, `simulate` without early stop) per batch size,
- the evolution kernel (`evaluate`: genomes x 6 environments, the ANN or --networks) per population size,
- the plain NumPy reference (`cdmjax/reference.py`, one swarm),
each as the best of three identical calls after a first one that compiles (`compile_s`
is the difference). Also prints the peak resident memory and the projected wall time of the
paper's full protocol on this machine: evolution (10 runs x 600 generations x 50
genomes x 6 evaluations x 200 s) and benchmark (4 rules x 8 cells x 1000 runs x 400 s
at full length; the benchmark stops batches early once every run has its metrics, but
smaller batches and the checks cost some of that back).
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (splits the CPU host into one device per core)

import argparse
import json
import platform
import resource
import sys

import jax

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules
from cdmjax.config import PRESET_HELP, preset_flag
from cdmjax.perf import (ALL_PAIRS_UP_TO, REPEATS, cpu_model, measure_benchmark, measure_evolution, measure_numpy, projection,
                         step_cost, step_events)


def _unsure(row) -> str:
    """', k unsure' for a mechanism with a fallback (those runs or genomes ran it)."""
    k = row.get("unsure_runs", row.get("unsure_genomes"))
    return "" if k is None else f", {k} unsure {'runs' if 'unsure_runs' in row else 'genomes'}"


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax throughput`."""
    ap = argparse.ArgumentParser(prog="cdmjax throughput", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--batches", default="64,256,1024,4096", help="benchmark-kernel batch sizes")
    ap.add_argument("--populations", default="10,50", help="evolution-kernel populations (x 10 runs x 6 envs)")
    ap.add_argument("--robots", default="", help="also time the benchmark kernel at these swarm sizes "
                    "(batch 1024), e.g. 10,40")
    ap.add_argument("--robots-batch", type=int, default=1024, help="batch of the --robots measurements (default 1024)")
    ap.add_argument("--grow-arena", action="store_true",
                    help="with --robots: grow the arena at 10 cm tiles to keep the density (default: same arena)")
    ap.add_argument("--neighbours", default="auto", choices=("auto", "all_pairs", "grid", "both"),
                    help="with --robots: how robots find their neighbours (the spatial layer, cdmjax/swarm/spatial.py; same outcomes); "
                         "both: each swarm size with all pairs (up to --all-pairs-up-to robots), then with the "
                         "cell lists (default auto)")
    ap.add_argument("--all-pairs-up-to", type=int, default=ALL_PAIRS_UP_TO,
                    help="with --neighbours both: the largest swarm timed with all pairs too (default 200; all "
                         "pairs at 500 robots and more take longer to compile than to be worth timing)")
    ap.add_argument("--mechanisms", default="", help="also time the benchmark kernel of each of these "
                    "mechanisms at batch 1024, e.g. vm,mr,hc1,hc2,dc,ann (the ANN with a random genome)")
    ap.add_argument("--networks", default="ann", help="networks of the evolution kernel, each timed at every "
                    "--populations (default ann; ann_table: the ANN looked up in its decision table)")
    ap.add_argument("--runs", type=int, default=10, help="evolutionary runs batched together (default 10)")
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per measurement (default 20)")
    ap.add_argument("--numpy-duration", type=float, default=5.0, help="seconds simulated by the NumPy reference")
    ap.add_argument("--mechanism", default="hc2", help="rule of the benchmark kernel (default hc2)")
    ap.add_argument("--preset", default="paper", type=preset_flag, help="model preset: " + PRESET_HELP)
    ap.add_argument("--repeats", type=int, default=REPEATS, help="timed calls per measurement, best kept (default 3)")
    ap.add_argument("--step-cost", default="",
                    help="also print XLA's cost analysis of one unblocked step (flops and bytes per run) at these "
                         "batch sizes, under both backend policies, e.g. 1024,65536 (compiles only, runs nothing)")
    ap.add_argument("--step-events", default="",
                    help="also time one step with each event set (none, a poll, a ground sample, a ground sample "
                         "and a broadcast round) and the rebuild of the rays' lists, per robot-step, on one "
                         "device, at ROBOTS:SEARCH pairs, e.g. 20:all_pairs,1000:grid (arena grown to the "
                         "density; batch --robots-batch)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    add_import(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import_modules(args.imports)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2

    rows = []
    say = (lambda r: None) if args.json else (lambda r: print(
        f"{r['kernel']:>9} {r['mechanism']:>4} batch {r['batch']:>6}: {r['robot_steps_per_s'] / 1e6:8.3f} M robot-steps/s "
        f"(compile {r['compile_s']:.1f} s)" + _unsure(r), flush=True))
    for b in [int(x) for x in args.batches.split(",") if x]:
        rows.append(measure_benchmark(args.mechanism, b, args.duration, args.preset, repeats=args.repeats))
        say(rows[-1])
    for n in [int(x) for x in args.robots.split(",") if x]:
        both = ("all_pairs", "grid") if n <= args.all_pairs_up_to else ("grid",)
        for how in (both if args.neighbours == "both" else (args.neighbours,)):
            rows.append(measure_benchmark(args.mechanism, args.robots_batch, args.duration, args.preset, robots=n,
                                          repeats=args.repeats, grow_arena=args.grow_arena, neighbours=how))
            rows[-1]["kernel"] = f"bench-N{n}-{rows[-1]['neighbours']}"
            say(rows[-1])
    for m in [x.strip() for x in args.mechanisms.split(",") if x.strip()]:
        rows.append(measure_benchmark(m, 1024, args.duration, args.preset, repeats=args.repeats))
        rows[-1]["kernel"] = f"mech-{m}"
        say(rows[-1])
    for net in [x.strip() for x in args.networks.split(",") if x.strip()]:
        for g in [int(x) for x in args.populations.split(",") if x]:
            rows.append(measure_evolution(g, args.runs, args.duration, args.preset, repeats=args.repeats,
                                          network=net))
            if net != "ann":  # the summary's evolution rate stays the paper's network's
                rows[-1]["kernel"] = f"evolution-{net}"
            say(rows[-1])
    if args.numpy_duration > 0:
        rows.append(measure_numpy(args.numpy_duration, args.preset))
        say(rows[-1])
    costs = [step_cost(b, args.mechanism, args.preset, policy) for policy in ("plain", "cpu")
             for b in (int(x) for x in args.step_cost.split(",") if x.strip())]
    events = []
    for pair in (x.strip() for x in args.step_events.split(",") if x.strip()):
        robots, _, how = pair.partition(":")
        events.append(step_events(int(robots), args.robots_batch, how or "auto", args.preset, args.mechanism,
                                  repeats=args.repeats))
        if not args.json:
            e = events[-1]
            print(f"step events N{e['robots']} {e['neighbours']}: " + ", ".join(
                f"{k} {v:.1f}" for k, v in e["step_ns_per_robot"].items()) + " ns per robot-step" + (
                f"; rebuild {e['rebuild_ns_per_robot']:.1f} ns a robot, at {e['rebuilt_share_of_polls']:.0%} of "
                "polls" if "rebuild_s" in e else ""), flush=True)
    if not args.json:
        for c in costs:
            print(f"step cost {c['policy']:>5} batch {c['batch']:>6}: {c['flops_per_run'] / 1e3:.1f} k flops, "
                  f"{c['bytes_per_run'] / 1e3:.1f} k bytes per run", flush=True)

    best = {k: max((r for r in rows if r["kernel"] == k), key=lambda r: r["robot_steps_per_s"], default=None)
            for k in ("benchmark", "evolution", "numpy")}
    bench_rate = best["benchmark"]["robot_steps_per_s"] if best["benchmark"] else float("nan")
    evo_rate = best["evolution"]["robot_steps_per_s"] if best["evolution"] else float("nan")
    summary = dict(
        robot_steps_per_s=bench_rate, best_batch=best["benchmark"]["batch"] if best["benchmark"] else None,
        evolution_robot_steps_per_s=evo_rate,
        numpy_robot_steps_per_s=best["numpy"]["robot_steps_per_s"] if best["numpy"] else None,
        peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        devices=[str(d) for d in jax.devices()], backend=jax.default_backend(), jax=jax.__version__,
        machine=platform.processor() or platform.machine(), cpu=cpu_model(),
        projection=projection(bench_rate, evo_rate, args.preset), rows=rows, step_costs=costs,
        step_events=events)
    if args.json:
        print(json.dumps(summary))
    else:
        pr = summary["projection"]
        print(f"best benchmark kernel {bench_rate / 1e6:.2f} M robot-steps/s, evolution kernel "
              f"{evo_rate / 1e6:.2f} M, NumPy reference {summary['numpy_robot_steps_per_s'] or float('nan'):.0f} "
              f"robot-steps/s; peak memory {summary['peak_rss_mb']:.0f} MB; devices {summary['devices']}")
        print(f"paper's full protocol at these rates: evolution {pr['evolution_s'] / 3600:.1f} h, benchmark "
              f"{pr['benchmark_s_full_length'] / 3600:.2f} h if every run went the full 400 s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
