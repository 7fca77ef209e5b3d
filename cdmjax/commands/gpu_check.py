"""Accelerator check: the kernel on a GPU against the CPU, its throughput, the projected protocol time.

    python -m experiments.gpu_check --write-reference   # on a CPU: store the CPU reference
    python -m experiments.gpu_check                     # on the GPU machine: compare and time

Needs only jax, flax, numpy and scipy (no evosax or shap), so that it runs on a bare
GPU image. The comparison runs one benchmark cell (HC2, rho* = 0.52, 1024 settings, 150 s)
and one fitness evaluation (32 genomes x 6 environments, 100 s) and compares them with
`docs/results/gpu_check_reference.json` (written on the CPU by --write-reference). The
GPU image runs another JAX version and other arithmetic, so single runs may diverge and
bit-identity is not expected; the check passes when
  - mean T_N differs by at most 4 standard errors of the difference,
  - E_N and the consensus fraction differ by at most 4 standard errors (binomial), and
  - the fitness values differ by at most 0.05 on average over the genomes (|mean
    difference|) and by at most 0.10 in mean absolute difference (F moves in steps of 1/20),
and exits 1 naming what disagreed. It also runs a 100-robot cell (HC2, 256 runs, 60 s)
with all pairs and with the cell lists (the spatial layer's neighbour search) on the
device itself, where every run must come out identical (not with --quick).

Then it times the benchmark kernel (HC2) and the evolution kernel (the ANN, 10 runs x
6 environments x batch/60 genomes) at --batches under the device's own backend policy
("plain" on a GPU, cdmjax/swarm/backend.py), and at --other-policy-batches under the
other ("cpu"), stopping a kernel's batches at the first that runs out of memory and
starting no measurement once --budget-s has passed. It prints one Markdown table
(rate, compile time, peak device memory so far) and one JSON object (also written to
--out after every row, so that a run cut short keeps what it measured) with the
projected time of the paper's whole protocol at the best rates. Last, the benchmark
kernel at --robots swarm sizes (arena grown to keep the density, batch --robots-batch)
with all pairs up to 200 robots and with the cell lists: the swarm-size rows of
`docs/devices.md` on the device.

    python -m experiments.gpu_check --quick      # about 2 minutes on one H100 (target)
    python -m experiments.gpu_check              # about 6 minutes
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (one device per CPU core when on a CPU)

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import numpy as np

from cdmjax.commands._flags import HelpFormatter, renamed
from cdmjax import benchmark, io, mechanisms
from cdmjax.config import get_preset, model_record, same_model
from cdmjax.evolution.fitness import FitnessTask, environments, evaluate
from cdmjax.mechanisms.network import N_GENES
from cdmjax.swarm.arena import WHITE

REFERENCE = Path(__file__).resolve().parents[2] / "docs" / "results" / "gpu_check_reference.json"  # in the checkout


CHECK_SETTINGS, CHECK_GENOMES, SE_TOLERANCE = 1024, 32, 4.0
FITNESS_MEAN_TOL, FITNESS_MAD_TOL = 0.05, 0.10


def small_results() -> dict:
    """The fixed computations compared between CPU and GPU."""
    p = benchmark.Protocol(settings=CHECK_SETTINGS, duration=150.0, seed=7)
    cell = benchmark.run_cell(mechanisms.get("hc2"), 0.52, WHITE, p, batch_size=CHECK_SETTINGS)
    pre = get_preset("paper")
    task = FitnessTask(patterns=3, rho=0.25, duration=100.0)
    settings, keys = environments(jax.random.PRNGKey(11), task, pre.config, pre.params)
    genomes = jax.random.uniform(jax.random.PRNGKey(12), (CHECK_GENOMES, N_GENES), minval=-4, maxval=4)
    fit = evaluate(genomes, settings, keys, task, pre.config, pre.params)
    return dict(consensus_time=np.nan_to_num(cell["consensus_time"], nan=-1.0).tolist(),
                exit=cell["exit"].astype(int).tolist(), fitness=np.asarray(fit).tolist())


def lists_check() -> dict:
    """A 100-robot cell with all pairs and with the cell lists on this device: the share
    of runs whose outcome (consensus time and opinion, exit) is identical (must be 1)."""
    from cdmjax.config import resized
    from cdmjax.swarm import arena, devices
    from cdmjax.swarm.simulator import simulate
    from cdmjax.swarm.spatial import Spatial

    p = resized(get_preset("paper"), 100)
    settings = arena.make_settings(jax.random.PRNGKey(13), 256, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(14), 256)
    runs = [simulate(mechanisms.get("hc2"), settings, keys, p.config, p.params, 60.0,
                     execution=dataclasses.replace(devices.default_execution(), spatial=Spatial(method=how)))
            for how in ("all_pairs", "grid")]
    same = np.ones(256, bool)
    for f in ("consensus_time", "consensus_opinion", "exit", "final_correct_fraction"):
        a, b = (np.nan_to_num(np.asarray(getattr(r, f), float), nan=-1.0) for r in runs)
        same &= a == b
    return dict(runs=256, identical_share=float(same.mean()))


def _within(diff: float, se: float, floor: float) -> bool:
    return abs(diff) <= SE_TOLERANCE * max(se, floor)


def compare(now: dict, ref: dict) -> dict:
    """Statistical agreement of two small_results(); `failed` names what disagreed."""
    t_now, t_ref = np.array(now["consensus_time"], float), np.array(ref["consensus_time"], float)
    a, b = t_now[t_now >= 0], t_ref[t_ref >= 0]
    failed = []
    if len(a) < 2 or len(b) < 2:
        failed.append("too few runs reached a consensus to compare T_N")
        t_diff = t_se = float("nan")
    else:
        t_diff = float(a.mean() - b.mean())
        t_se = float(np.sqrt(a.var(ddof=1) / len(a) + b.var(ddof=1) / len(b)))
        if not _within(t_diff, t_se, 1e-9):
            failed.append(f"mean T_N {a.mean():.2f} vs {b.mean():.2f} s ({t_diff / max(t_se, 1e-9):.1f} SE)")
    out = dict(identical_run_share=float(np.mean(np.isclose(t_now, t_ref, atol=1e-3))) if len(t_now) == len(t_ref)
               else float("nan"), mean_consensus_time=[float(a.mean()), float(b.mean())] if len(a) and len(b) else None,
               t_diff_in_se=t_diff / t_se if t_se and not np.isnan(t_se) else float("nan"))
    for name, x, y in (("E_N", np.array(now["exit"], float), np.array(ref["exit"], float)),
                       ("consensus fraction", (t_now >= 0).astype(float), (t_ref >= 0).astype(float))):
        pooled = (x.sum() + y.sum()) / (len(x) + len(y))
        se = float(np.sqrt(pooled * (1 - pooled) * (1 / len(x) + 1 / len(y))))
        diff = float(x.mean() - y.mean())
        out[name] = [float(x.mean()), float(y.mean())]
        if not _within(diff, se, 1.0 / len(x)):
            failed.append(f"{name} {x.mean():.3f} vs {y.mean():.3f} ({diff / max(se, 1e-9):.1f} SE)")
    f_now, f_ref = np.array(now["fitness"], float), np.array(ref["fitness"], float)
    if f_now.shape != f_ref.shape:
        failed.append(f"fitness of {f_now.shape} genomes vs {f_ref.shape}")
    else:
        mean_diff, mad = float(np.mean(f_now - f_ref)), float(np.mean(np.abs(f_now - f_ref)))
        out.update(fitness_mean_diff=mean_diff, fitness_mean_abs_diff=mad,
                   fitness_identical_share=float(np.mean(f_now == f_ref)))
        if abs(mean_diff) > FITNESS_MEAN_TOL:
            failed.append(f"fitness differs by {mean_diff:+.3f} on average (tolerance {FITNESS_MEAN_TOL})")
        if mad > FITNESS_MAD_TOL:
            failed.append(f"fitness mean absolute difference {mad:.3f} (tolerance {FITNESS_MAD_TOL})")
    return dict(out, failed=failed, passed=not failed)


def peak_memory_bytes() -> int | None:
    """The default device's peak memory in use so far (None where the backend keeps no count)."""
    try:
        stats = jax.local_devices()[0].memory_stats()
    except Exception:  # noqa: BLE001  (a backend without memory statistics)
        return None
    return None if not stats else stats.get("peak_bytes_in_use")


def _out_of_memory(e: Exception) -> bool:
    text = f"{type(e).__name__} {e}".lower()
    return "resource_exhausted" in text or "out of memory" in text or "oom" in text.split()


def timings(batches, other_batches, duration: float, repeats: int, budget_s: float, start: float, record,
            robots=(), robots_batch: int = 1024) -> list:
    """Rows of the benchmark and evolution kernels at each batch and policy, then of the
    benchmark kernel at each swarm size of `robots` in a grown arena, with all pairs (up
    to 200 robots) and with the grid (see the module doc)."""
    from cdmjax.perf import ALL_PAIRS_UP_TO, measure_benchmark, measure_evolution
    from cdmjax.swarm import backend, devices

    own = backend.resolve("auto")
    other = backend.CPU if own == backend.PLAIN else backend.PLAIN
    rows = []

    def timed(kernel, policy, batch, measure) -> bool:
        """One row, or a skipped one (the budget spent; out of memory, which returns False)."""
        if time.perf_counter() - start > budget_s:
            rows.append(dict(kernel=kernel, policy=policy, batch=batch, skipped="time budget spent"))
            record(rows)
            return True
        try:
            row = measure()
        except Exception as e:  # noqa: BLE001  (out of memory skips the row)
            if not _out_of_memory(e):
                raise
            rows.append(dict(kernel=kernel, policy=policy, batch=batch, skipped="out of memory"))
            record(rows)
            return False
        rows.append(dict(row, kernel=kernel, peak_memory_bytes=peak_memory_bytes()))
        record(rows)
        print(f"{kernel:>9} {policy:>5} batch {batch:>7}: {row['robot_steps_per_s'] / 1e9:.3f} G robot-steps/s "
              f"(compile {row['compile_s']:.1f} s, {row.get('neighbour_overflows', 0)} overflows)", file=sys.stderr,
              flush=True)
        return True

    for policy, sizes in ((own, batches), (other, other_batches)):
        execution = devices.Execution(policy=policy)
        for b in sizes:  # out of memory ends a kernel's batches
            if not timed("benchmark", policy, b, lambda: measure_benchmark("hc2", b, duration, "paper",
                                                                           repeats=repeats, execution=execution)):
                break
        for b in sizes:
            if not timed("evolution", policy, b, lambda: measure_evolution(max(1, round(b / 60)), 10, duration,
                                                                           "paper", repeats=repeats,
                                                                           execution=execution)):
                break
    for n in robots:
        for how in (("all_pairs", "grid") if n <= ALL_PAIRS_UP_TO else ("grid",)):
            timed(f"bench-N{n}-{how}", own, robots_batch, lambda: measure_benchmark(
                "hc2", robots_batch, duration, "paper", robots=n, grow_arena=True, neighbours=how, repeats=repeats))
    return rows


def markdown(rows) -> str:
    """The timing rows as one Markdown table."""
    lines = ["| kernel | policy | batch | G robot-steps/s | compile (s) | peak memory (GiB) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        if "skipped" in r:
            lines.append(f"| {r['kernel']} | {r['policy']} | {r['batch']} | {r['skipped']} | | |")
            continue
        mem = r.get("peak_memory_bytes")
        lines.append(f"| {r['kernel']} | {r['policy']} | {r['batch']} | {r['robot_steps_per_s'] / 1e9:.3f} | "
                     f"{r['compile_s']:.1f} | {'' if mem is None else f'{mem / 2**30:.2f}'} |")
    return "\n".join(lines)


def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax gpu_check`."""
    ap = argparse.ArgumentParser(prog="cdmjax gpu_check", description=__doc__,
                                 formatter_class=HelpFormatter)
    ap.add_argument("--write-reference", action="store_true", help="store this machine's results as the reference")
    ap.add_argument("--reference", default=str(REFERENCE),
                    help="the CPU reference's file (default: docs/results/gpu_check_reference.json of the "
                         "checkout; from an installed package, give the checkout's file)")
    ap.add_argument("--quick", action="store_true",
                    help="the agreement check and batches 4096,16384 under the device's policy alone, 10 s runs")
    ap.add_argument("--batches", default=None,
                    help="batch sizes (runs) timed under the device's own policy, for both kernels "
                         "(default 4096,16384,65536,262144; 4096,16384 with --quick)")
    ap.add_argument("--other-policy-batches", default=None,
                    help="batch sizes timed under the other policy (the CPU's forms on a GPU; default 16384, "
                         "none with --quick); '' for none")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds per timing (default 20; 10 with --quick)")
    ap.add_argument("--repeats", type=int, default=None,
                    help="timed calls per measurement, best kept (default 2; 1 with --quick)")
    ap.add_argument("--budget-s", type=float, default=None,
                    help="start no measurement after this many seconds (default 330; 100 with --quick)")
    ap.add_argument("--robots", default=None,
                    help="then the benchmark kernel at these swarm sizes in a grown arena, all pairs (to 200 "
                         "robots) and the grid (default 20,200,1000; --quick: none)")
    ap.add_argument("--robots-batch", type=int, default=1024, help="batch of the --robots rows (default 1024)")
    ap.add_argument("--out", default="", help="also write the JSON object to this file (after every row)")
    renamed(ap, "--json-out", "--out")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    defaults = (("4096,16384", "", 10.0, 1, 100.0, "") if args.quick else
                ("4096,16384,65536,262144", "16384", 20.0, 2, 330.0, "20,200,1000"))
    for name, value in zip(("batches", "other_policy_batches", "duration", "repeats", "budget_s", "robots"), defaults):
        if getattr(args, name) is None:
            setattr(args, name, value)
    model = get_preset("paper")
    reference = Path(args.reference)
    if not args.write_reference:  # check the reference before any compute
        if not reference.exists():
            print(f"error: no reference at {reference}; write it on a CPU with --write-reference", file=sys.stderr)
            return 2
        try:
            ref = json.loads(reference.read_text())
        except ValueError:
            print(f"error: {reference} is not JSON; write it again with --write-reference", file=sys.stderr)
            return 2
        if not same_model(ref.get("model"), model):
            print(f"error: {reference} was computed with another model than today's 'paper' preset; "
                  f"write it again on a CPU with --write-reference", file=sys.stderr)
            return 2
    start = time.perf_counter()
    out = dict(backend=jax.default_backend(), devices=[str(d) for d in jax.devices()], jax=jax.__version__)
    now = small_results()
    out["check_s"] = time.perf_counter() - start
    if args.write_reference:
        io.atomic_write_json(reference, dict(now, backend=out["backend"], jax=out["jax"], model=model_record(model)))
        print(json.dumps(dict(out, wrote=str(reference))))
        return 0
    out["comparison"] = compare(now, ref)
    if not args.quick:
        out["neighbour_lists"] = lists_check()
        if out["neighbour_lists"]["identical_share"] < 1.0:
            out["comparison"]["failed"].append(f"neighbour lists change "
                                               f"{1 - out['neighbour_lists']['identical_share']:.1%} "
                                               f"of the 100-robot runs on this device")
            out["comparison"]["passed"] = False

    def record(rows):
        out["rows"] = rows
        if args.out:
            io.atomic_write_json(Path(args.out), out)

    rows = timings(_ints(args.batches), _ints(args.other_policy_batches), args.duration, args.repeats,
                   args.budget_s, start, record, _ints(args.robots), args.robots_batch)
    from cdmjax.perf import projection

    done = [r for r in rows if "skipped" not in r]
    best = {k: max((r["robot_steps_per_s"] for r in done if r["kernel"] == k), default=None)
            for k in ("benchmark", "evolution")}
    out.update(robot_steps_per_s=best["benchmark"], evolution_robot_steps_per_s=best["evolution"], rows=rows,
               wall_s=time.perf_counter() - start)
    if best["benchmark"] and best["evolution"]:
        out["projection"] = projection(best["benchmark"], best["evolution"], "paper")
    record(rows)
    print(markdown(rows))
    print(json.dumps(out))
    for reason in out["comparison"]["failed"]:
        print(f"disagrees with the CPU reference: {reason}", file=sys.stderr)
    return 0 if out["comparison"]["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
