"""Fidelity study: VM, MR, HC1, HC2 against the paper's Table 1, one model option changed per row.

    python -m experiments.fidelity --settings 1000 --out results/fidelity
    python -m experiments.fidelity --difficulties 0.25,0.52,0.67,0.82 --variants base,no-send-in-receive

Each variant changes one option of the base preset (dt, listening during exploration,
body model, sensing range, queue size, sending during the receive window, the
avoidance turn's reference, keeping a known sender's first-heard entry; for the argos
preset the original code's timers, avoidance and MR ties). Writes fidelity.csv
(one row per variant, mechanism, colour and difficulty, with each variant's sensing
periods) and fidelity.md. The paper's numbers exist for rho* = 0.25 only (the others are
withheld from our copy), so dT/dE are empty elsewhere. Finished cells are cached in
--out/raw under a key of the whole protocol (preset, settings, seed, duration, variant).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from cdmjax.commands._flags import renamed
from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.config import PRESET_HELP, preset_flag, get_preset, model_digest, override, validate_difficulty
from cdmjax.swarm.arena import BLACK, BLACK_OPINION, COLOURS, WHITE, WHITE_OPINION

# Table 1 of the paper at rho* = 0.25: (mean T_N in s, E_N in %) per (mechanism, dominant).
PAPER_025 = {
    ("vm", BLACK): (94.9, 100.0), ("vm", WHITE): (94.9, 100.0),
    ("mr", BLACK): (69.5, 96.7), ("mr", WHITE): (69.5, 96.7),
    ("hc1", BLACK): (52.9, 100.0), ("hc1", WHITE): (51.5, 100.0),
    ("hc2", BLACK): (50.6, 100.0), ("hc2", WHITE): (51.1, 100.0),
}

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
    "walk-timers-twice": {"walk_timers_twice": True},
    "mr-tie-to-dominant": {},  # the model unchanged; MR's ties go to the dominant colour (MR_TIES)
    "vector-avoidance": {"vector_avoidance": True},
    # the three together: the `argos-code` preset, MR's ties to the dominant colour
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
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    d = benchmark.Protocol
    ap.add_argument("--settings", type=int, default=d.settings, help=f"settings per cell (default {d.settings})")
    ap.add_argument("--preset", default="beeground", type=preset_flag, help="base preset (default beeground): " + PRESET_HELP)
    ap.add_argument("--variants", default=",".join(VARIANTS), help=f"comma-separated, of: {', '.join(VARIANTS)}")
    ap.add_argument("--difficulties", default="0.25", help="comma-separated rho* (default 0.25)")
    renamed(ap, "--rho", "--difficulties")
    ap.add_argument("--duration", type=float, default=d.duration, help=f"seconds per run (default {d.duration:g})")
    ap.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    ap.add_argument("--out", default="results/fidelity")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    out = Path(args.out)
    try:
        base = get_preset(args.preset)
        protocol = benchmark.Protocol(settings=args.settings, duration=args.duration, seed=args.seed,
                                      preset=base)
        rhos = [validate_difficulty(float(x)) for x in args.difficulties.split(",") if x.strip()]
        names = [v.strip() for v in args.variants.split(",") if v.strip()]
        unknown = [v for v in names if v not in VARIANTS]
        if unknown:
            raise ValueError(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
        presets = {v: override(base, **VARIANTS[v]) for v in names}
        io.check_out_folder(out)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    rows, cache = [], cell_cache(out, protocol)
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
                    ref_t, ref_e = PAPER_025.get((mech, dom), (math.nan, math.nan)) if rho == 0.25 else (math.nan,
                                                                                                      math.nan)
                    rows.append(dict(variant=vname, mechanism=mech, dominant=dom, rho=rho, periods=periods,
                                     dt=p.config.dt, settings=s["settings"],
                                     mean_consensus_time=s["mean_consensus_time"],
                                     exit_probability=s["exit_probability"],
                                     consensus_fraction=s["consensus_fraction"], paper_T=ref_t, paper_E=ref_e / 100,
                                     rel_T=s["mean_consensus_time"] / ref_t - 1,
                                     dE_points=100 * s["exit_probability"] - ref_e))
                    print(f"{vname:>24} rho*={rho:g} {mech:>4} {dom}: T_N {s['mean_consensus_time']:6.1f} s "
                          f"E_N {100 * s['exit_probability']:5.1f} % [{time.time() - t0:.0f} s]",
                          file=sys.stderr, flush=True)
    io.atomic_write_csv(out / "fidelity.csv", rows)
    lines = ["| variant | rho* | mechanism | dominant | T_N [s] | paper | dT | E_N [%] | paper | dE [pt] |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if math.isnan(r["paper_T"]):
            ref_t = d_t = ref_e = d_e = ""
        else:
            ref_t, d_t = f"{r['paper_T']}", f"{100 * r['rel_T']:+.1f} %"
            ref_e, d_e = f"{100 * r['paper_E']:.1f}", f"{r['dE_points']:+.1f}"
        lines.append(f"| {r['variant']} | {r['rho']:g} | {r['mechanism']} | {r['dominant']} "
                     f"| {r['mean_consensus_time']:.1f} | {ref_t} | {d_t} | {100 * r['exit_probability']:.1f} "
                     f"| {ref_e} | {d_e} |")
    lines += ["", "Sensing periods per variant:", ""]
    for vname in names:
        lines.append(f"- {vname}: dt {presets[vname].config.dt:g} s; " + "; ".join(
            f"{k.removesuffix('_period')} {sec:g} s = {n} steps" for k, (sec, n) in presets[vname].config.periods().items()))
    io.atomic_write_text(out / "fidelity.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
