"""Follow the evolved networks over generations: accuracy and colour bias of each snapshot.

    python -m experiments.snapshots --evolved docs/results/evolution --out results/snapshots
    python -m experiments.snapshots --evolved DIR --difficulties 0.52,0.82 --settings 200
    python -m experiments.snapshots --evolved DIR --evolved DIR_SEED1 --out results/snapshots_both

Benchmarks each run's best genome of every snapshot (DIR/snapshots/best_gen*.json, written
by experiments.evolve every --snapshot-every generations) next to VM and MR, on the
benchmark's settings (the first --settings of each cell). --evolved may be repeated:
the networks of several evolutions are then named by replicate (s1-evo3, as the benchmark
names them) and counted together per generation. Writes snapshots.csv (generation,
network, rho, dominant, T_N, E_N, C_N), snapshot_summary.csv and snapshots.md (per
generation and difficulty: networks more accurate than VM and MR in both colours, median
and maximum colour bias |E_N White - E_N Black|) and fig_snapshots.png/pdf. Finished cells
are cached in --out/raw by genome, so a re-run continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import NamedTuple

import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_evolved, add_import, import_modules, renamed
from cdmjax import benchmark as bench
from cdmjax import io, mechanisms, metrics
from cdmjax.config import PRESET_HELP, preset_flag, validate_difficulty
from cdmjax.evolution.individuals import (load_individuals, network_key, network_name, network_of, preset_of,
                                          replicate_tags)
from cdmjax.swarm.arena import BLACK, COLOURS, WHITE


def snapshot_files(evolution: Path) -> list[tuple[int, Path]]:
    """(generation, file) of every snapshot of an evolution folder, oldest first."""
    files = sorted((evolution / "snapshots").glob("best_gen*.json"))
    if not files:
        raise FileNotFoundError(f"no snapshots in {evolution / 'snapshots'}")
    return [(int(f.stem.removeprefix("best_gen")), f) for f in files]


class Evolution(NamedTuple):
    """One evolution of --evolved: its replicate tag, network mechanism and snapshots."""

    tag: str
    network: mechanisms.Mechanism
    individuals: dict[int, list[dict]]  # {generation: each run's best individual}
    preset: str


def evolutions(folders) -> list[Evolution]:
    """Every snapshot of the evolution folders, read before any compute; each evolution's
    tag is "" for one, its replicate's (s<seed>, as the benchmark names it) for several."""
    snaps = [snapshot_files(Path(folder)) for folder in folders]
    firsts = [files[0][1] for files in snaps]
    return [Evolution(tag, mechanisms.get(network_of(first)), {gen: load_individuals(f) for gen, f in files},
                      preset_of(first) or "paper")
            for tag, first, files in zip(replicate_tags(firsts), firsts, snaps)]


def common_preset(evolved: list[Evolution]) -> str:
    """The model preset the evolutions ran under; ValueError where they differ."""
    presets = sorted({e.preset for e in evolved})
    if len(presets) > 1:
        raise ValueError(f"--evolved: evolutions of different presets ({', '.join(presets)}); choose one with --preset")
    return presets[0]


def summarize(rows: list[dict], baselines: dict) -> list[dict]:
    """Per (generation, rho): networks above both baselines in both colours, colour bias."""
    out = []
    for gen in sorted({r["generation"] for r in rows}):
        for rho in sorted({r["rho"] for r in rows}):
            by = {(r["network"], r["dominant"]): r for r in rows if r["generation"] == gen and r["rho"] == rho}
            nets = sorted({n for n, _ in by}, key=network_key)
            bias = [abs(by[n, WHITE]["E_N"] - by[n, BLACK]["E_N"]) for n in nets]
            better = sum(all(by[n, d]["E_N"] > baselines[rho, d] for d in COLOURS) for n in nets)
            out.append(dict(generation=gen, rho=rho, networks=len(nets), more_accurate_both_colours=better,
                            median_colour_bias=float(np.median(bias)), max_colour_bias=float(np.max(bias)),
                            median_E_N_White=float(np.median([by[n, WHITE]["E_N"] for n in nets])),
                            median_E_N_Black=float(np.median([by[n, BLACK]["E_N"] for n in nets]))))
    return out


def figure(summary: list[dict], out_base) -> list[str]:
    from cdmjax.analysis.figures import plt, save

    rhos = sorted({r["rho"] for r in summary})
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.2))
    for rho in rhos:
        sub = [r for r in summary if r["rho"] == rho]
        g = [r["generation"] for r in sub]
        axes[0].plot(g, [r["more_accurate_both_colours"] for r in sub], marker="o", label=f"rho*={rho:g}")
        axes[1].plot(g, [100 * r["median_colour_bias"] for r in sub], marker="o", label=f"rho*={rho:g}")
    axes[0].set_ylabel("networks more accurate than VM and MR\n(both colours)")
    axes[1].set_ylabel("median colour bias |E_N W - E_N B| [pt]")
    for ax in axes:
        ax.set_xlabel("generation")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, out_base)


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax snapshots`."""
    ap = argparse.ArgumentParser(prog="cdmjax snapshots", description=__doc__,
                                 formatter_class=HelpFormatter)
    add_evolved(ap, "an evolution's folder (with snapshots/); required; repeat it for several evolutions, whose "
                    "networks are then named by replicate (s1-evo3)")
    renamed(ap, "--evolution", "--evolved")
    ap.add_argument("--difficulties", default="0.52,0.67,0.82", help="comma-separated difficulties rho*")
    ap.add_argument("--settings", type=int, default=200, help="settings per cell (default 200)")
    ap.add_argument("--duration", type=float, default=bench.Protocol.duration,
                    help=f"seconds per run (default {bench.Protocol.duration:g})")
    ap.add_argument("--seed", type=int, default=bench.Protocol.seed, help=f"seed (default {bench.Protocol.seed})")
    ap.add_argument("--preset", default=None, type=preset_flag,
                    help="model preset (default: the evolutions' own, from their snapshots' setup; else paper): "
                         + PRESET_HELP)
    ap.add_argument("--out", default="results/snapshots", help="output folder; finished cells are cached in its raw/")
    add_import(ap)
    return ap


def main(argv=None) -> int:
    ap = parser()
    args = ap.parse_args(argv)
    if not args.evolved:  # not required=True: the old spelling --evolution fills it too
        ap.error("the following argument is required: --evolved")
    try:
        import_modules(args.imports)
        evolved = evolutions(args.evolved)
        rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        preset = args.preset or common_preset(evolved)
        protocol = bench.Protocol(settings=args.settings, duration=args.duration, seed=args.seed, preset=preset)
        io.check_out_folder(args.out)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out = Path(args.out)
    meta_path = out / "protocol.json"
    if meta_path.exists():
        try:
            old = json.loads(meta_path.read_text())
        except ValueError:
            old = None
        if not protocol.matches(old):
            print(f"error: {out} holds snapshots of another protocol or model; use another --out", file=sys.stderr)
            return 2
    io.atomic_write_json(meta_path, protocol.record())
    cache = bench.CellCache(out / "raw")

    def cell(name, mech, params, rho, dom):
        res = cache.get(name, rho, dom, params)
        if res is None:
            res = bench.run_cell(mech, rho, dom, protocol, mech_params=params)
            cache.put(name, rho, dom, res, params)
        return res

    start = time.time()
    baselines = {}
    for rho in rhos:
        for dom in COLOURS:
            baselines[rho, dom] = max(metrics.exit_probability(cell(b, mechanisms.get(b), None, rho, dom)["exit"])
                                      for b in ("vm", "mr"))
    rows = []
    for gen in sorted({g for e in evolved for g in e.individuals}):
        for e in evolved:
            for ind in e.individuals.get(gen, []):
                name, genome = network_name(ind["run"], e.tag), np.asarray(ind["genome"], np.float32)
                for rho in rhos:
                    for dom in COLOURS:
                        res = cell(name, e.network, genome, rho, dom)
                        s = metrics.summarize(res["consensus_time"], res["exit"])
                        rows.append(dict(generation=gen, network=name, rho=rho, dominant=dom,
                                         T_N=s["mean_consensus_time"], E_N=s["exit_probability"],
                                         C_N=s["consensus_fraction"]))
        print(f"generation {gen}: done ({time.time() - start:.0f} s)", file=sys.stderr)
    summary = summarize(rows, baselines)
    io.atomic_write_csv(out / "snapshots.csv", rows)
    io.atomic_write_csv(out / "snapshot_summary.csv", summary)
    lines = ["# Snapshots of the best networks over generations", "",
             f"{protocol.settings} settings per cell, {protocol.duration:g} s; more accurate: E_N above the higher "
             "of VM's and MR's in both colours.", "",
             "| generation | rho* | more accurate than VM and MR | median colour bias | max colour bias "
             "| median E_N White | median E_N Black |", "|---|---|---|---|---|---|---|"]
    for r in summary:
        lines.append(f"| {r['generation']} | {r['rho']:g} | {r['more_accurate_both_colours']} of {r['networks']} "
                     f"| {100 * r['median_colour_bias']:.1f} pt | {100 * r['max_colour_bias']:.1f} pt "
                     f"| {100 * r['median_E_N_White']:.1f} % | {100 * r['median_E_N_Black']:.1f} % |")
    io.atomic_write_text(out / "snapshots.md", "\n".join(lines) + "\n")
    figure(summary, out / "fig_snapshots")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
