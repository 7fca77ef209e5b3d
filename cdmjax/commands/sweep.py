"""Generalisation sweep: every mechanism over communication range, swarm size, queue size
and floor structure.

    python -m experiments.sweep --out results/sweep
    python -m experiments.sweep --grid comm_range=0.2,0.4 --grid n_robots=20,40 --full --evolved none

Default grid (one axis at a time around the preset's values; --full for every
combination): communication range 0.1, 0.3, 0.5, 0.7 m; swarm size 10, 20, 50, 100
robots with the arena grown at the preset's tile size to keep the density
(--fixed-arena keeps it); queue capacity 1, 2, 4, 8 (l = |Q| / |Q|max); floor
structure: uniform tiles (scale 0) and clustered floors at smoothing scales 1, 2, 4
tiles, always with the exact tile count of rho*. Rows: the rules named by --mechanisms
and each evolved network of --evolved (an evolution's folder or its best_individuals.json;
repeat it for several evolutions, whose rows are then named by replicate, s1-evo3, as the
benchmark names them; "none" for rules only).

Writes sweep.csv (one tidy row per row x grid point x colour x rho*: T_N, E_N, the
consensus fraction, the Kaplan-Meier restricted mean and median of the consensus time
with the runs that reach none censored at --duration, the floor's
same-colour-neighbour fraction), heat maps of E_N and
T_N per rho* (heatmap_E_rho<rho>.png/pdf, heatmap_T_rho<rho>.png/pdf) and setup.json
(the protocol, the grid, the wall time). With three swarm sizes or more, also growth.csv
(per row and rho*: the restricted mean's growth with N, fitted as a power law T ~ N^alpha
with its 95 % interval, as a + b ln N and as a + b N, compared by AIC;
cdmjax/analysis/scaling.py)
and growth.png/pdf/json (T_N against N). Finished cells are cached under --out/raw; a
re-run with the same protocol only computes what is missing.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from cdmjax.commands._flags import HelpFormatter, add_evolved, add_import, evolved_networks, import_modules, renamed
from cdmjax import benchmark, io, mechanisms, sweep
from cdmjax.analysis import figures, scaling
from cdmjax.config import PRESET_HELP, preset_flag, validate_difficulty
from cdmjax.mechanisms import networks
from cdmjax.swarm.arena import COLOURS


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax sweep`."""
    d = benchmark.Protocol
    ap = argparse.ArgumentParser(prog="cdmjax sweep", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--difficulties", default="0.52", help="comma-separated difficulties rho* (default 0.52)")
    renamed(ap, "--rho", "--difficulties")
    ap.add_argument("--settings", type=int, default=100, help="settings per cell (default 100)")
    ap.add_argument("--duration", type=float, default=d.duration, help=f"seconds per run (default {d.duration:g})")
    ap.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    ap.add_argument("--preset", default="paper", type=preset_flag, help="base model (default paper): " + PRESET_HELP)
    ap.add_argument("--mechanisms", default="vm,mr,hc1,hc2,dc", help="rules (default vm,mr,hc1,hc2,dc)")
    add_evolved(ap, "an evolution's folder (or its best_individuals.json), e.g. docs/results/evolution in the "
                    "checkout, whose networks are swept beside the rules; repeat it for several evolutions, whose "
                    "rows are then named by replicate (s1-evo3); 'none' adds none (without networks: the rules only)")
    ap.add_argument("--grid", action="append", default=[], metavar="AXIS=V1,V2,...",
                    help=f"replace an axis's values; axes: {', '.join(sweep.AXES)} (repeatable)")
    ap.add_argument("--full", action="store_true", help="every combination instead of one axis at a time")
    ap.add_argument("--fixed-arena", action="store_true", help="keep the arena's size for every swarm size")
    ap.add_argument("--out", default="results/sweep", help="output folder; finished cells are cached in its raw/")
    add_import(ap)
    return ap


def parse(argv):
    return parser().parse_args(argv)


def evolved_paths(values: list[str]) -> list[str]:
    """The evolutions of --evolved; 'none' (the rules only, the single flag's old default) adds none."""
    return [v for v in values if v.lower() != "none"]


def sweep_rows(rules: list[str], evolved: list[str]) -> list[sweep.Entry]:
    """The sweep's rows, checked before any compute: the rules by name, then every network of
    the evolutions `evolved` (evo<run>, or <replicate>-evo<run> for several evolutions)."""
    for r in rules:
        if networks.evolvable(mechanisms.get(r).name):
            raise ValueError(f"{r} needs a genome: give networks with --evolved")
    evolved_rows = [sweep.Entry(n.name, mechanisms.get(n.network), n.genome) for n in evolved_networks(evolved)]
    return sweep.entries(rules) + evolved_rows


def main(argv=None) -> int:
    args = parse(argv)
    out = Path(args.out)
    try:
        import_modules(args.imports)
        protocol = benchmark.Protocol(settings=args.settings, duration=args.duration, seed=args.seed,
                                      preset=args.preset)
        rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        grid = sweep.parse_grid(args.grid)
        rules = [x.strip() for x in args.mechanisms.split(",") if x.strip()]
        evolved = evolved_paths(args.evolved)
        rows_of = sweep_rows(rules, evolved)
        if not rows_of:
            raise ValueError("nothing to sweep: no --mechanisms and --evolved none")
        points = sweep.grid_points(protocol.preset, grid, args.full)
        groups = sweep.groups(protocol.preset, points, args.fixed_arena)
        io.check_out_folder(out)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cache = sweep.cache_for(out, protocol, args.fixed_arena)
    print(f"{len(points)} grid points in {len(groups)} kernel shapes, {len(rows_of)} rows, "
          f"{len(rhos)} difficulties, {protocol.settings} settings per cell", file=sys.stderr, flush=True)
    start, rows = time.time(), []
    for rho in rhos:
        for shape, pts in groups.items():
            preset = sweep.point_preset(protocol.preset, pts[0], args.fixed_arena)
            batch = None
            for entry in rows_of:
                cells = {(p, dom): cache.get(f"{entry.name}_{p.tag}", rho, dom, entry.genome)
                         for p in pts for dom in COLOURS}
                if any(c is None for c in cells.values()):
                    t0 = time.time()
                    batch = batch or sweep.group_batch(protocol, preset, pts, rho)
                    cells = sweep.run_group(entry, protocol, preset, pts, rho, batch)
                    for (p, dom), cell in cells.items():
                        cache.put(f"{entry.name}_{p.tag}", rho, dom, cell, entry.genome)
                    print(f"rho*={rho:g} N={shape[0]} Q={shape[1]} G={shape[2]} {entry.name:>6}: "
                          f"{len(pts)} points x 2 colours x {protocol.settings} runs [{time.time() - t0:.0f} s]",
                          file=sys.stderr, flush=True)
                index = sweep.floor_index(protocol, preset, pts, rho) if batch is None else batch[3]
                for p in pts:
                    for dom in COLOURS:
                        rows.append(sweep.row(entry, p, preset, rho, dom, cells[p, dom], index[p],
                                              protocol.duration))
    wall = time.time() - start
    order = {p.values(): i for i, p in enumerate(points)}
    rows.sort(key=lambda r: (r["rho"], order[(r["comm_range"], r["n_robots"], r["queue_size"], r["cluster_scale"])],
                             [e.name for e in rows_of].index(r["mechanism"]), COLOURS.index(r["dominant"])))
    io.atomic_write_csv(out / "sweep.csv", rows)
    centre = sweep.grid_points(protocol.preset, grid)[0]
    paths = []
    for rho in rhos:
        for metric in ("E", "T"):
            paths += figures.sweep_heatmap([r for r in rows if r["rho"] == rho], metric, centre, grid,
                                           out / f"heatmap_{metric}_rho{rho:g}")
    if len(grid["n_robots"]) >= 3:  # the consensus time's growth with the swarm size, the other axes at the centre
        sized = [r for r in rows if all(float(r[a]) == float(getattr(centre, a)) for a in sweep.AXES if a != "n_robots")]
        growth = scaling.growth_rows(sized)
        io.atomic_write_csv(out / "growth.csv", growth, fieldnames=scaling.GROWTH_FIELDS)
        paths += figures.growth_figure(sized, growth, out / "growth")
    io.atomic_write_json(out / "setup.json", dict(
        protocol.record(), rhos=rhos, grid={a: list(grid[a]) for a in sweep.AXES}, full=args.full,
        fixed_arena=args.fixed_arena, rows=[e.name for e in rows_of], evolved=evolved,
        points=len(points), kernel_shapes=len(groups), wall_s=round(wall, 1)))
    print(f"wrote {out / 'sweep.csv'} ({len(rows)} rows) and {len(paths)} figures in {wall:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
