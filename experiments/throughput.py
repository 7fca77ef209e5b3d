"""Robot-steps per second of the simulation kernel at several batch sizes.

    python -m experiments.throughput                 # table on stderr-free stdout
    python -m experiments.throughput --json          # one JSON object (robot_steps_per_s = best)

Each figure is the second of two identical calls (the first compiles), without early
stopping, so it measures the kernel itself. `compile_s` is the first call's extra time.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax import arena, mechanisms, simulator
from cdmjax.config import get_preset


def measure(mechanism: str, batch: int, duration: float, preset: str, mech_params=None) -> dict:
    """Time one batched rollout; returns a dict of figures."""
    p = get_preset(preset)
    settings = arena.make_settings(jax.random.PRNGKey(0), batch, 0.25, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    mech = mechanisms.get(mechanism)
    mp = None if mech_params is None else jnp.broadcast_to(mech_params, (batch,) + mech_params.shape)

    def run():
        r = simulator.simulate(mech, settings, keys, p.config, p.params, duration, mech_params=mp)
        return jax.block_until_ready(r.final_correct_fraction)

    t0 = time.perf_counter()
    run()
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    run()
    wall = time.perf_counter() - t0
    robot_steps = batch * p.config.n_steps(duration) * p.config.n_robots
    return dict(mechanism=mechanism, batch=batch, duration_s=duration, preset=preset, wall_s=wall,
                compile_s=max(0.0, first - wall), robot_steps=robot_steps,
                robot_steps_per_s=robot_steps / wall)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.throughput", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batches", default="16,64,256,1024", help="batch sizes (runs per call)")
    ap.add_argument("--duration", type=float, default=50.0, help="simulated seconds per run (default 50)")
    ap.add_argument("--mechanism", default="hc2", help="mechanism of the benchmark kernel (default hc2)")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    args = ap.parse_args(argv)
    rows = []
    for b in [int(x) for x in args.batches.split(",")]:
        rows.append(measure(args.mechanism, b, args.duration, args.preset))
        if not args.json:
            r = rows[-1]
            print(f"{r['mechanism']:>5} batch {r['batch']:>6}: {r['robot_steps_per_s'] / 1e6:7.2f} M robot-steps/s "
                  f"({r['wall_s']:.2f} s for {r['robot_steps'] / 1e6:.0f} M; compile {r['compile_s']:.1f} s)")
    best = max(rows, key=lambda r: r["robot_steps_per_s"])
    summary = dict(robot_steps_per_s=best["robot_steps_per_s"], best_batch=best["batch"],
                   devices=[str(d) for d in jax.devices()], jax=jax.__version__,
                   machine=platform.processor() or platform.machine(), rows=rows)
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"best: {best['robot_steps_per_s'] / 1e6:.2f} M robot-steps/s at batch {best['batch']} "
              f"on {summary['devices']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
