"""Fidelity study: VM, MR, HC1, HC2 at rho* = 0.25 against the paper's Table 1, per model option.

    python -m experiments.fidelity --settings 1000 --out results/fidelity

Each variant changes one option of the base preset (dt, listening during exploration,
body model, sensing range, queue size). Writes fidelity.csv and fidelity.md.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.config import get_preset, override

# Table 1 of the paper at rho* = 0.25: (mean T_N in s, E_N in %) per (mechanism, dominant).
PAPER_025 = {
    ("vm", "Black"): (94.9, 100.0), ("vm", "White"): (94.9, 100.0),
    ("mr", "Black"): (69.5, 96.7), ("mr", "White"): (69.5, 96.7),
    ("hc1", "Black"): (52.9, 100.0), ("hc1", "White"): (51.5, 100.0),
    ("hc2", "Black"): (50.6, 100.0), ("hc2", "White"): (51.1, 100.0),
}

VARIANTS = {
    "base": {},
    "dt=0.1": {"dt": 0.1},
    "listen-in-receive-only": {"listen_during_exploration": 0.0},
    "contact": {"body_model": "contact"},
    "range=10cm": {"ray_range": 0.10},
    "queue=2": {"queue_size": 2},
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.fidelity", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--settings", type=int, default=1000)
    ap.add_argument("--preset", default="beeground", help="base preset (default beeground)")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--rho", type=float, default=0.25)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="results/fidelity")
    args = ap.parse_args(argv)
    out = Path(args.out)
    base = get_preset(args.preset)
    protocol = benchmark.Protocol(settings=args.settings, duration=400.0, seed=args.seed,
                                  preset=args.preset).validate()
    rows = []
    for vname in args.variants.split(","):
        p = override(base, **VARIANTS[vname])
        for mech in ("vm", "mr", "hc1", "hc2"):
            for dom in ("White", "Black"):
                cache = out / "raw" / f"{vname}_{mech}_{dom}.npz"
                t0 = time.time()
                if cache.exists():
                    with np.load(cache) as z:
                        res = {k: z[k] for k in z.files}
                else:
                    res = benchmark.run_cell(mechanisms.get(mech), args.rho, dom, protocol,
                                             config=p.config, params=p.params)
                    io.atomic_write_npz(cache, **res)
                s = metrics.summarize(res["consensus_time"], res["exit"])
                ref_t, ref_e = PAPER_025.get((mech, dom), (math.nan, math.nan))
                rows.append(dict(variant=vname, mechanism=mech, dominant=dom, rho=args.rho,
                                 settings=s["settings"], mean_consensus_time=s["mean_consensus_time"],
                                 exit_probability=s["exit_probability"], paper_T=ref_t, paper_E=ref_e / 100,
                                 rel_T=s["mean_consensus_time"] / ref_t - 1,
                                 dE_points=100 * s["exit_probability"] - ref_e))
                print(f"{vname:>24} {mech:>4} {dom}: T_N {s['mean_consensus_time']:6.1f} s (paper {ref_t}) "
                      f"E_N {100 * s['exit_probability']:5.1f} % (paper {ref_e}) [{time.time() - t0:.0f} s]",
                      file=sys.stderr, flush=True)
    io.atomic_write_csv(out / "fidelity.csv", rows)
    lines = ["| variant | mechanism | dominant | T_N [s] | paper | dT | E_N [%] | paper | dE [pt] |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['variant']} | {r['mechanism']} | {r['dominant']} | {r['mean_consensus_time']:.1f} | "
                     f"{r['paper_T']} | {100 * r['rel_T']:+.1f} % | {100 * r['exit_probability']:.1f} | "
                     f"{100 * r['paper_E']:.1f} | {r['dE_points']:+.1f} |")
    io.atomic_write_text(out / "fidelity.md", "\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
