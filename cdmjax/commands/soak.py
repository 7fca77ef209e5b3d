"""Soak check: every preset x mechanism for many steps, every invariant at every step.

    python -m experiments.soak                         # 1e8 robot-steps in total
    python -m experiments.soak --robot-steps 2e6 --runs 16

Each preset (paper, beeground, argos) x mechanism (vm, mr, hc1, hc2, and the ANN with
random genomes U[-4, 4]) gets an equal share of --robot-steps (at least
--min-per-combination, 1e6), as --runs
runs of random settings at random difficulties. Checks cdmjax/invariants.py at every
step: finite state, every robot inside the arena, rigid bodies (argos) overlapping by
at most the stated tolerance, queue counts and filled slots consistent, unique senders,
opinions in {0, 1}. Prints one line per combination and exits 1 naming the first
violation (invariant, run, step) of each failing one.
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (one device per CPU core)

import argparse
import json
import sys
import time
import zlib

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax.commands._flags import HelpFormatter, add_import, import_modules
from cdmjax import invariants, mechanisms
from cdmjax.swarm import arena
from cdmjax.config import PRESETS, get_preset
from cdmjax.mechanisms.network import N_GENES
from cdmjax.swarm.arena import BLACK, WHITE

MECHANISMS = ("vm", "mr", "hc1", "hc2", "dc", "ann")


def run_one(preset_name: str, mech_name: str, runs: int, n_steps: int, seed: int) -> dict:
    p = get_preset(preset_name)
    # a stable hash of the case (Python's str hash is salted per process)
    key = jax.random.fold_in(jax.random.PRNGKey(seed), zlib.crc32(f"{preset_name}/{mech_name}".encode()) % (1 << 30))
    k_rho, k_set, k_run, k_gen = jax.random.split(key, 4)
    settings = []
    rhos = np.asarray(jax.random.choice(k_rho, jnp.array([0.25, 0.52, 0.67, 0.82]), (runs,)))
    for i, rho in enumerate(rhos):
        s = arena.make_settings(jax.random.fold_in(k_set, i), 1, float(rho), p.config, p.params,
                                WHITE if i % 2 == 0 else BLACK)
        settings.append(s)
    settings = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *settings)
    keys = jax.random.split(k_run, runs)
    mp = None
    if mech_name == "ann":
        mp = jax.random.uniform(k_gen, (runs, N_GENES), minval=-4.0, maxval=4.0)
    res = invariants.soak(mechanisms.get(mech_name), settings, keys, p.config, p.params, n_steps, mech_params=mp)
    return dict(preset=preset_name, mechanism=mech_name, runs=runs, steps=n_steps,
                robot_steps=runs * n_steps * p.config.n_robots, **res)


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax soak`."""
    ap = argparse.ArgumentParser(prog="cdmjax soak", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--robot-steps", type=float, default=1e8, help="total robot-steps (default 1e8)")
    ap.add_argument("--min-per-combination", type=float, default=1e6,
                    help="robot-steps at least per preset x mechanism (default 1e6)")
    ap.add_argument("--runs", type=int, default=64, help="runs per combination (default 64)")
    ap.add_argument("--presets", default=",".join(PRESETS), help="comma-separated model presets")
    ap.add_argument("--mechanisms", default=",".join(MECHANISMS),
                    help="comma-separated mechanisms; ann with random genomes U[-4, 4]")
    ap.add_argument("--seed", type=int, default=0, help="seed of the settings, difficulties and genomes")
    add_import(ap)
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        import_modules(args.imports)
        presets = [get_preset(x.strip()).name for x in args.presets.split(",") if x.strip()]
        mechs = [mechanisms.get(x.strip()).name for x in args.mechanisms.split(",") if x.strip()]
        if args.runs < 1 or not args.robot_steps > 0:
            raise ValueError("--runs and --robot-steps must be positive")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    share = max(args.robot_steps / (len(presets) * len(mechs)), args.min_per_combination)
    failed, total, rows = False, 0, []
    start = time.time()
    for pname in presets:
        n = get_preset(pname).config.n_robots
        contact = get_preset(pname).config.body_model == "contact"
        n_steps = int(np.ceil(share / (args.runs * n)))
        for mname in mechs:
            t0 = time.time()
            r = run_one(pname, mname, args.runs, n_steps, args.seed)
            total += r["robot_steps"]
            first = {}
            for inv, run, step in r["violations"]:
                first.setdefault(inv, (run, step))
            overlap = f", deepest body overlap {100 * r['max_overlap']:.2f} cm" if contact else ""
            status = "ok" if not first else "VIOLATED " + "; ".join(
                f"{inv} (run {run}, step {step})" for inv, (run, step) in first.items())
            print(f"{pname:>9} {mname:>4}: {r['robot_steps'] / 1e6:.1f} M robot-steps ({r['runs']} runs x "
                  f"{r['steps']} steps){overlap} [{time.time() - t0:.0f} s]: {status}", file=sys.stderr, flush=True)
            failed |= bool(first)
            rows.append(dict(preset=pname, mechanism=mname, robot_steps=r["robot_steps"],
                             max_overlap_m=r["max_overlap"] if contact else None,
                             violations=len(r["violations"])))
    print(json.dumps(dict(total_robot_steps=total, wall_s=time.time() - start, failed=failed, rows=rows)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
