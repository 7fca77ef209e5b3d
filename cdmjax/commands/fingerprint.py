"""Fingerprints of the kernel: hashes of fixed outcome and trajectory arrays, to prove a rewrite changes nothing.

    python -m experiments.fingerprint --check            # compare with the stored hashes
    python -m experiments.fingerprint --check --subset quick
    python -m experiments.fingerprint --write            # store them anew, deliberately

Each case simulates fixed settings and keys and hashes (SHA-256 of the bytes) every
array it returns. The full set: every registered rule family (VM, MR, HC1, HC2, HC3, DC
and the decision network, the latter on one evolved and one random genome) under every
preset at two difficulties (48 runs of 120 s each, both colours), each mechanism's 60 s
trajectory, early stop (chunks of 200 and 700 steps), a late window, and 50- and
100-robot swarms (arena grown to keep the density). `quick` is a subset of a few cases
that the test suite checks, `robots` the swarm-size cases. `--neighbours grid` runs every
case with the cell lists instead of all pairs: the same hashes.

The hashes are tied to the JAX version and the CPU's instruction set they were made
with (stored beside them): on another JAX, or another CPU, XLA may round differently,
and --check says so before it compares. A refactor or a speed-up must leave every hash
unchanged; a change of the model changes them, and is then stored with --write.
"""

from __future__ import annotations

import cdmjax.commands  # noqa: F401  (one device per CPU core when on a CPU)

import argparse
import dataclasses
import hashlib
import json
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax.commands._flags import HelpFormatter
from cdmjax import io, mechanisms
from cdmjax.config import get_preset, resized
from cdmjax.swarm import arena, devices, simulator
from cdmjax.swarm.spatial import METHODS, Spatial

STORE = Path(__file__).resolve().parents[2] / "tests" / "data" / "fingerprints.json"  # in the checkout
PRESETS = ("paper", "beeground", "argos", "argos-code")
RULES = ("vm", "mr", "hc1", "hc2", "hc3", "dc", "ann")
DIFFICULTIES = (0.52, 0.82)
RUNS, DURATION, TRAJECTORY_DURATION = 48, 120.0, 60.0
QUICK = ("outcome/hc2/paper/0.52", "outcome/ann/paper/0.52", "trajectory/dc/paper", "early_stop/vm/200")
RESULT_FIELDS = ("consensus_time", "consensus_opinion", "exit", "final_correct_fraction",
                 "late_correct_fraction", "steps")


def _genomes(n: int) -> np.ndarray:
    """n fixed genomes of the 4-3-1 network, uniform in [-4, 4]: weights large enough that
    the decisions depend on every input (the U[-0.5, 0.5] start is nearly flat)."""
    from cdmjax.mechanisms.network import N_GENES
    rnd = np.asarray(jax.random.uniform(jax.random.PRNGKey(21), (n, N_GENES), minval=-4.0, maxval=4.0))
    return rnd.astype(np.float32)


def _settings(n_runs: int, rho: float, config, params, seed: int = 0):
    """n_runs settings, half White- and half Black-dominant (mirrors of each other), and keys."""
    half = n_runs // 2
    white = arena.make_settings(jax.random.PRNGKey(100 + seed), half, rho, config, params, arena.WHITE)
    black = arena.make_settings(jax.random.PRNGKey(100 + seed), half, rho, config, params, arena.BLACK)
    settings = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), white, black)
    return settings, jax.random.split(jax.random.PRNGKey(200 + seed), n_runs)


def _mech_params(name: str, n_runs: int):
    return jnp.asarray(_genomes(n_runs)) if name == "ann" else None


def _result_arrays(result) -> dict:
    return {f: np.asarray(getattr(result, f)) for f in RESULT_FIELDS}


def _preset(name: str, n: int | None = None):
    return get_preset(name) if n is None else resized(get_preset(name), n)


def _outcome(rule: str, preset: str, rho: float, **kw) -> dict:
    p = _preset(preset)
    settings, keys = _settings(RUNS, rho, p.config, p.params)
    res = simulator.simulate(mechanisms.get(rule), settings, keys, p.config, p.params, DURATION,
                             mech_params=_mech_params(rule, RUNS), **kw)
    return _result_arrays(res)


def _trajectory(rule: str, preset: str) -> dict:
    p = _preset(preset)
    settings, keys = _settings(2, 0.52, p.config, p.params)
    one = jax.tree_util.tree_map(lambda x: x[0], settings)
    mp = None if rule != "ann" else jnp.asarray(_genomes(1)[0])
    trace, res = simulator.trajectory(mechanisms.get(rule), one, keys[0], p.config, p.params,
                                      TRAJECTORY_DURATION, mech_params=mp)
    out = {f"trace.{k}": np.asarray(getattr(trace, k)) for k in ("position", "heading", "opinion", "decided",
                                                                  "inputs")}
    return out | _result_arrays(res)


def _robots(rule: str, n: int, preset: str = "paper") -> dict:
    p = _preset(preset, n)
    settings, keys = _settings(16, 0.52, p.config, p.params)
    res = simulator.simulate(mechanisms.get(rule), settings, keys, p.config, p.params, 60.0,
                             mech_params=_mech_params(rule, 16))
    return _result_arrays(res)


def cases() -> dict:
    """{case name: a function returning {array name: array}}, in a fixed order, each run
    under the process's default execution (`fingerprints` sets its neighbour search)."""
    out = {}
    for rule in RULES:
        for preset in PRESETS:
            for rho in DIFFICULTIES:
                out[f"outcome/{rule}/{preset}/{rho}"] = (lambda r=rule, p=preset, d=rho: _outcome(r, p, d))
    for rule in RULES:
        out[f"trajectory/{rule}/paper"] = lambda r=rule: _trajectory(r, "paper")
    for rule in ("hc2", "vm", "ann"):
        for chunk in (200, 700):
            out[f"early_stop/{rule}/{chunk}"] = (
                lambda r=rule, c=chunk: _outcome(r, "paper", 0.52, early_stop=True, chunk_steps=c))
    for rule in ("hc2", "vm", "ann"):
        out[f"late_window/{rule}"] = lambda r=rule: _outcome(r, "paper", 0.52, late_window=30.0)
    for rule in ("hc2", "vm"):
        for n in (50, 100):
            out[f"robots/{rule}/{n}"] = lambda r=rule, n=n: _robots(r, n)
        out[f"robots/{rule}/50/argos"] = lambda r=rule: _robots(r, 50, "argos")
    return out


def digest(a: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes (NaNs hash by their bit pattern)."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:32]


def fingerprints(names, neighbours: str = "auto") -> dict:
    """{case: {array: digest}} for the named cases, each run with the neighbour search
    `neighbours` (Spatial.method; the same arrays whichever)."""
    table = cases()
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"unknown fingerprint case(s): {', '.join(unknown)}")
    before = devices.default_execution()
    devices.set_default_execution(dataclasses.replace(before, spatial=Spatial(method=neighbours)))
    try:
        return {n: {k: digest(v) for k, v in table[n]().items()} for n in names}
    finally:
        devices.set_default_execution(before)


def environment() -> dict:
    """What the hashes are tied to: JAX's version and the CPU's vector extensions."""
    flags = set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                flags = set(line.split(":", 1)[1].split())
                break
    except OSError:
        pass
    isa = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    return dict(jax=jax.__version__, jaxlib=jax.lib.__version__ if hasattr(jax.lib, "__version__") else "",
                backend=jax.default_backend(), machine=platform.machine(), isa=isa)


def compare(got: dict, stored: dict) -> list[str]:
    """The 'case: array' names whose digests differ from (or are missing in) the stored ones."""
    bad = []
    for case, arrays in got.items():
        ref = stored.get(case)
        if ref is None:
            bad.append(f"{case}: not stored")
            continue
        bad += [f"{case}: {k}" for k, v in arrays.items() if ref.get(k) != v]
        bad += [f"{case}: {k} (not computed)" for k in ref if k not in arrays]
    return bad


def parser() -> argparse.ArgumentParser:
    """The flags of `cdmjax fingerprint`."""
    ap = argparse.ArgumentParser(prog="cdmjax fingerprint", description=__doc__,
                                 formatter_class=HelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="compare with the stored hashes; exit 1 on a difference")
    mode.add_argument("--write", action="store_true", help="compute every case and store its hashes")
    mode.add_argument("--list", action="store_true", help="list the cases")
    ap.add_argument("--subset", default="all",
                    help="all (default), quick (the test suite's cases), robots (the swarm sizes) or a "
                         "comma-separated list of cases")
    ap.add_argument("--policy", default="auto", choices=["auto", "cpu", "plain"],
                    help="the backend's forms to run (default auto: cpu on a CPU); every policy must give "
                         "the stored hashes")
    ap.add_argument("--neighbours", default="auto", choices=METHODS,
                    help="the neighbour search of every case (cdmjax/swarm/spatial.py; default auto: all pairs "
                         "at these sizes); every choice must give the stored hashes")
    ap.add_argument("--store", default=str(STORE), help=f"the hashes' file (default {STORE.relative_to(STORE.parents[2])})")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    devices.set_default_execution(dataclasses.replace(devices.default_execution(), policy=args.policy))
    table = cases()
    if args.list:
        print("\n".join(table))
        return 0
    subsets = dict(all=list(table), quick=list(QUICK), robots=[n for n in table if n.startswith("robots/")])
    names = subsets.get(args.subset) or [s.strip() for s in args.subset.split(",") if s.strip()]
    store = Path(args.store)
    try:
        if args.write and (args.subset != "all" or args.neighbours != "auto"):
            raise ValueError("--write stores every case with the default neighbour search: drop --subset and "
                             "--neighbours")
        stored = None
        if args.check:
            if not store.exists():
                raise FileNotFoundError(f"no stored fingerprints at {store}; make them with --write")
            stored = json.loads(store.read_text())
            here, there = environment(), stored["environment"]
            if (here["jax"], here["backend"], here["isa"]) != (there["jax"], there["backend"], there["isa"]):
                print(f"warning: the fingerprints were made with {there}, this is {here}: "
                      "differences may come from XLA's arithmetic, not from the code", file=sys.stderr)
        got = {}
        t0 = time.perf_counter()
        for n in names:
            got |= fingerprints([n], args.neighbours)
            print(f"{n}: {len(got[n])} arrays ({time.perf_counter() - t0:.0f} s)", file=sys.stderr, flush=True)
    except (ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.write:
        io.atomic_write_json(store, dict(environment=environment(), cases=got))
        print(f"{sum(len(v) for v in got.values())} arrays of {len(got)} cases stored in {store}")
        return 0
    bad = compare(got, stored["cases"])
    n_arrays = sum(len(v) for v in got.values())
    if bad:
        print(f"{len(bad)} of {n_arrays} arrays differ:\n  " + "\n  ".join(bad))
        return 1
    print(f"all {n_arrays} arrays of {len(got)} cases equal the stored fingerprints")
    return 0


if __name__ == "__main__":
    sys.exit(main())
