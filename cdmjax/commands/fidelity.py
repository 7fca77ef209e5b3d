"""Fidelity study: VM, MR, HC1, HC2 against the paper's Table 1, one model option changed per row.

    python -m experiments.fidelity --settings 1000 --out results/fidelity
    python -m experiments.fidelity --difficulties 0.25,0.52,0.67,0.82 --models base,no-send-in-receive

Each variant changes one option of the base preset (dt, listening during exploration,
body model, sensing range, queue size, sending during the receive window, the
avoidance turn's reference, keeping a known sender's first-heard entry; for the argos
preset the original code's timers, avoidance and MR ties). Writes fidelity.csv
(one row per variant, mechanism, colour and difficulty, with each variant's sensing
periods, and each cell's distance from the paper's Table 1 in standard errors, z_T and
z_E: cdmjax.analysis.paper_table) and fidelity.md: a table of the cells per variant, and
the variants ranked by their distance from the paper (the sum of z_T^2 + z_E^2 over
their cells, smallest first: the criterion the default model is chosen by). Finished cells
are cached in --out/raw under a key of the whole protocol (preset, settings, seed,
duration, variant).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from cdmjax.commands._flags import HelpFormatter, renamed
from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.analysis.paper_table import cell_deviation, distance, paper_table
from cdmjax.config import PRESET_HELP, preset_flag, get_preset, model_digest, override, validate_difficulty
from cdmjax.swarm.arena import BLACK_OPINION, COLOURS, WHITE, WHITE_OPINION

VARIANTS = {
    "base": {},
    # 0.15 s is not a whole number of 0.1 s steps: the proximity poll is stated, every step
    "dt=0.1": {"dt": 0.1, "proximity_period": 0.1},
    "listen-in-receive-only": {"listen_during_exploration": False},
    "contact": {"body_model": "contact"},
    "range=10cm": {"ray_range": 0.10},
    "queue=2": {"queue_size": 2},
    "no-send-in-receive": {"broadcast_while_receiving": False},
    "avoid-from-heading": {"avoid_from_heading": True},
    "keep-first-heard": {"refresh_known_sender": False},
    "keep-first-heard+listen-in-receive-only": {"refresh_known_sender": False, "listen_during_exploration": False},
    "walk-timers-twice": {"walk_timers_twice": True},
    "mr-tie-to-dominant": {},  # the model unchanged; MR's ties go to the dominant colour (MR_TIES)
    "vector-avoidance": {"vector_avoidance": True},
    # the two model options together (one contact pass, where the `argos-code` preset has 4),
    # with MR's ties to the dominant colour
    "argos-code": {"vector_avoidance": True, "walk_timers_twice": True},
}
# Variants that change a mechanism's parameters instead of the model: MR's tie colour is
# the cell's dominant colour, as in the original ARGoS runs (ties to colour index 0,
# which was the majority colour there).
MR_TIES = {"mr-tie-to-dominant", "argos-code"}


def cell_cache(out: Path, protocol: benchmark.Protocol) -> benchmark.CellCache:
    """Cells in raw/<key>/<variant>_<mech>_rho<rho>_<dom>.npz, the key naming the whole protocol."""
    key = f"{protocol.preset.name}-{model_digest(protocol.preset)}_s{protocol.settings}_seed{protocol.seed}_d{protocol.duration:g}"
    return benchmark.CellCache(out / "raw" / key)


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax fidelity`."""
    ap = argparse.ArgumentParser(prog="cdmjax fidelity", description=__doc__,
                                 formatter_class=HelpFormatter)
    d = benchmark.Protocol
    ap.add_argument("--settings", type=int, default=d.settings, help=f"settings per cell (default {d.settings})")
    ap.add_argument("--preset", default="beeground", type=preset_flag, help="base preset (default beeground): " + PRESET_HELP)
    ap.add_argument("--models", default=",".join(VARIANTS),
                    help=f"the model variants, each one option of --preset changed; comma-separated, of: "
                         f"{', '.join(VARIANTS)} (default all)")
    renamed(ap, "--variants", "--models")
    ap.add_argument("--difficulties", default="0.25,0.52,0.67,0.82",
                    help="comma-separated rho* (default 0.25,0.52,0.67,0.82, the paper's four)")
    renamed(ap, "--rho", "--difficulties")
    ap.add_argument("--duration", type=float, default=d.duration, help=f"seconds per run (default {d.duration:g})")
    ap.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    ap.add_argument("--out", default="results/fidelity", help="output folder; finished cells are cached in its raw/")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    out = Path(args.out)
    try:
        base = get_preset(args.preset)
        protocol = benchmark.Protocol(settings=args.settings, duration=args.duration, seed=args.seed,
                                      preset=base)
        rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        names = [v.strip() for v in args.models.split(",") if v.strip()]
        unknown = [v for v in names if v not in VARIANTS]
        if unknown:
            raise ValueError(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
        presets = {v: override(base, **VARIANTS[v]) for v in names}
        io.check_out_folder(out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows, cache, paper = [], cell_cache(out, protocol), paper_table()
    for vname in names:
        p = presets[vname]
        periods = "; ".join(f"{k.removesuffix('_period')} {sec:g} s = {n} steps"
                            for k, (sec, n) in p.config.periods().items())
        for rho in rhos:
            for mech in ("vm", "mr", "hc1", "hc2"):
                for dom in COLOURS:
                    t0 = time.time()
                    try:
                        res = cache.get(f"{vname}_{mech}", rho, dom)
                    except ValueError as e:
                        print(f"error: {e}", file=sys.stderr)
                        return 2
                    if res is None:
                        mp = None
                        if vname in MR_TIES and mech == "mr":
                            mp = np.int32(WHITE_OPINION if dom == WHITE else BLACK_OPINION)
                        res = benchmark.run_cell(mechanisms.get(mech), rho, dom,
                                                 dataclasses.replace(protocol, preset=p), mech_params=mp)
                        cache.put(f"{vname}_{mech}", rho, dom, res)
                    s = metrics.summarize(res["consensus_time"], res["exit"])
                    ref_t, ref_e = paper.get((mech, dom, rho), (math.nan, math.nan))
                    dev = (cell_deviation(res["consensus_time"], res["exit"], ref_t, ref_e)
                           if (mech, dom, rho) in paper else {})
                    rows.append(dict(variant=vname, mechanism=mech, dominant=dom, rho=rho, periods=periods,
                                     dt=p.config.dt, settings=s["settings"],
                                     mean_consensus_time=s["mean_consensus_time"],
                                     exit_probability=s["exit_probability"],
                                     consensus_fraction=s["consensus_fraction"], paper_T=ref_t, paper_E=ref_e,
                                     rel_T=dev.get("rel_T", math.nan), dE_points=dev.get("dE_points", math.nan),
                                     sd_T=dev.get("sd_consensus_time", math.nan), z_T=dev.get("z_T", math.nan),
                                     z_E=dev.get("z_E", math.nan)))
                    print(f"{vname:>24} rho*={rho:g} {mech:>4} {dom}: T_N {s['mean_consensus_time']:6.1f} s "
                          f"E_N {100 * s['exit_probability']:5.1f} % [{time.time() - t0:.0f} s]",
                          file=sys.stderr, flush=True)
    io.atomic_write_csv(out / "fidelity.csv", rows)
    lines = markdown(rows, names)
    lines += ["", "Sensing periods per variant:", ""]
    for vname in names:
        lines.append(f"- {vname}: dt {presets[vname].config.dt:g} s; " + "; ".join(
            f"{k.removesuffix('_period')} {sec:g} s = {n} steps" for k, (sec, n) in presets[vname].config.periods().items()))
    io.atomic_write_text(out / "fidelity.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def ranking(rows: list[dict], names: list[str]) -> list[dict]:
    """Per variant, over its cells with a paper value: their count, the distance from the
    paper (paper_table.distance), the cells within 2 standard errors in both T_N and E_N,
    the mean |dT| in per cent and |dE| in points; closest first."""
    out = []
    for v in names:
        cells = [r for r in rows if r["variant"] == v and not math.isnan(r["z_T"])]
        if not cells:
            continue
        out.append(dict(variant=v, cells=len(cells), distance=distance(cells),
                        within_2se=sum(abs(r["z_T"]) <= 2 and abs(r["z_E"]) <= 2 for r in cells),
                        mean_abs_dT_percent=100 * float(np.mean([abs(r["rel_T"]) for r in cells])),
                        mean_abs_dE_points=float(np.mean([abs(r["dE_points"]) for r in cells]))))
    return sorted(out, key=lambda r: r["distance"])


def markdown(rows: list[dict], names: list[str]) -> list[str]:
    """fidelity.md's lines: the ranking, then each variant's cells against the paper."""
    lines = []
    ranked = ranking(rows, names)
    if ranked:
        lines += ["Distance from the paper's Table 1: the sum of z_T^2 + z_E^2 over the cells (z: our cell "
                  "minus the paper's in standard errors of both samples, the paper's 1000 settings counted); "
                  "smallest first.", "",
                  "| variant | cells | distance | within 2 SE (T and E) | mean abs dT | mean abs dE |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {r['variant']} | {r['cells']} | {r['distance']:.1f} | {r['within_2se']} "
                  f"| {r['mean_abs_dT_percent']:.1f} % | {r['mean_abs_dE_points']:.1f} pt |" for r in ranked]
        lines.append("")
    for v in names:
        lines += [f"### {v}", "",
                  "| rho* | mechanism | dominant | T_N [s] | paper | dT | z_T | E_N [%] | paper | dE [pt] | z_E |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in (r for r in rows if r["variant"] == v):
            if math.isnan(r["paper_T"]):
                ref = ["", "", "", "", "", ""]
            else:
                ref = [f"{r['paper_T']:.1f}", f"{100 * r['rel_T']:+.1f} %", f"{r['z_T']:+.1f}",
                       f"{100 * r['paper_E']:.1f}", f"{r['dE_points']:+.1f}", f"{r['z_E']:+.1f}"]
            lines.append(f"| {r['rho']:g} | {r['mechanism']} | {r['dominant']} | {r['mean_consensus_time']:.1f} "
                         f"| {ref[0]} | {ref[1]} | {ref[2]} | {100 * r['exit_probability']:.1f} | {ref[3]} "
                         f"| {ref[4]} | {ref[5]} |")
        lines.append("")
    return lines


if __name__ == "__main__":
    sys.exit(main())
