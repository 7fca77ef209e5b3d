"""Generalisation sweeps: every mechanism over a grid of model and arena parameters.

A grid point fixes the communication range, the swarm size (with the arena grown at
the preset's tile size to keep the density, or fixed), the queue capacity and the
floor's structure (uniform tiles, or clustered at a length scale, at the same rho*).
Points that share array shapes (swarm size, queue, tiles per side) form a group and
run in one kernel call per mechanism: the communication range is a per-run model
parameter (simulate's run_params) and the floor is part of each run's setting.

Every point uses the benchmark's settings and run keys for its rho* (same seed: the
same poses, opinions and keys; the floor drawn from the same key), so that grid
points differ only in what they vary. Colours are paired as in the benchmark.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax import benchmark, mechanisms, metrics
from cdmjax.analysis import scaling
from cdmjax.config import Preset, model_digest, override, resized, validate_difficulty
from cdmjax.swarm import arena, devices
from cdmjax.swarm.arena import COLOURS, WHITE
from cdmjax.swarm.simulator import simulate

AXES = ("comm_range", "n_robots", "queue_size", "cluster_scale")
DEFAULT_GRID = {
    "comm_range": (0.1, 0.3, 0.5, 0.7),  # m
    "n_robots": (10, 20, 50, 100),
    "queue_size": (1, 2, 4, 8),  # |Q|max; l = |Q| / |Q|max stays the network's input
    "cluster_scale": (0.0, 1.0, 2.0, 4.0),  # tiles; 0 = uniform random tiles
}
CENTRE = "centre"  # the `varied` value of the point every axis passes through
FULL = "grid"  # the `varied` value of points of a full factorial grid


@dataclasses.dataclass(frozen=True)
class Point:
    """One grid point: what it varies and the values of all four axes."""

    varied: str
    comm_range: float
    n_robots: int
    queue_size: int
    cluster_scale: float

    @property
    def tag(self) -> str:
        return f"c{self.comm_range:g}_n{self.n_robots}_q{self.queue_size}_s{self.cluster_scale:g}"

    def values(self) -> tuple:
        return tuple(getattr(self, a) for a in AXES)


def parse_grid(specs: list[str]) -> dict[str, tuple]:
    """`axis=v1,v2,...` strings over DEFAULT_GRID; ValueError on an unknown axis or a bad value."""
    grid = dict(DEFAULT_GRID)
    for spec in specs:
        name, _, vals = spec.partition("=")
        name = name.strip().replace("-", "_")
        if name not in AXES or not vals.strip():
            raise ValueError(f"--grid takes axis=v1,v2,... with an axis of {', '.join(AXES)}; got {spec!r}")
        cast = int if name in ("n_robots", "queue_size") else float
        try:
            grid[name] = tuple(cast(v) for v in vals.split(",") if v.strip())
        except ValueError:
            raise ValueError(f"--grid {name}: values must be {cast.__name__}s, got {vals!r}") from None
    for v in grid["comm_range"]:
        if not (v > 0 and math.isfinite(v)):
            raise ValueError(f"communication range must be positive, got {v}")
    for v in grid["n_robots"]:
        if v < 2 or v % 2:
            raise ValueError(f"swarm sizes must be even and >= 2 for a 50/50 start, got {v}")
    for v in grid["queue_size"]:
        if v < 1:
            raise ValueError(f"queue sizes must be >= 1, got {v}")
    for v in grid["cluster_scale"]:
        if not (v >= 0 and math.isfinite(v)):
            raise ValueError(f"cluster scales must be >= 0 tiles, got {v}")
    return grid


def grid_points(base: Preset, grid: dict[str, tuple], full: bool = False) -> list[Point]:
    """The points of a sweep around `base` (the preset's values and uniform tiles).

    One-at-a-time (default): the centre, then each axis's values with the other axes at
    the centre (each point once). `full`: every combination."""
    centre = dict(comm_range=float(base.params.comm_range), n_robots=base.config.n_robots,
                  queue_size=base.config.queue_size, cluster_scale=0.0)
    if full:
        return [Point(FULL, *vals) for vals in itertools.product(*(grid[a] for a in AXES))]
    points = [Point(CENTRE, **centre)]
    seen = {points[0].values()}
    for axis in AXES:
        for v in grid[axis]:
            p = Point(axis, **{**centre, axis: v})
            if p.values() not in seen:
                seen.add(p.values())
                points.append(p)
    return points


def point_preset(base: Preset, point: Point, fixed_arena: bool = False) -> Preset:
    """The model of a point (its communication range left to the runs): the swarm size,
    the queue, and the arena, grown to keep the base density at the base tile size
    (tiles per side rounded) unless `fixed_arena`."""
    return override(resized(base, point.n_robots, fixed_arena), queue_size=point.queue_size)


def groups(base: Preset, points: list[Point], fixed_arena: bool = False) -> dict[tuple, list[Point]]:
    """Points by shape (swarm size, queue, tiles per side): each group is one kernel call."""
    out: dict[tuple, list[Point]] = {}
    for p in points:
        pre = point_preset(base, p, fixed_arena)
        out.setdefault((pre.config.n_robots, pre.config.queue_size, pre.config.grid_tiles), []).append(p)
    return out


@dataclasses.dataclass(frozen=True)
class Entry:
    """A row of a sweep: a rule (genome None) or one evolved network."""

    name: str
    mechanism: mechanisms.Mechanism
    genome: Any = None


def entries(rule_names: list[str]) -> list[Entry]:
    """The sweep's rows of registered rules, by name (the command adds the evolved networks)."""
    return [Entry(n, mechanisms.get(n)) for n in rule_names]


def cache_for(out: Path, protocol: benchmark.Protocol, fixed_arena: bool) -> benchmark.CellCache:
    """Cells under out/raw/<key>, the key naming the base model and the protocol."""
    key = (f"{protocol.preset.name}-{model_digest(protocol.preset)}_s{protocol.settings}_seed{protocol.seed}"
           f"_d{protocol.duration:g}{'_fixed' if fixed_arena else ''}")
    return benchmark.CellCache(Path(out) / "raw" / key)


def floor_index(protocol: benchmark.Protocol, preset: Preset, points: list[Point], rho: float) -> dict:
    """Each point's mean same-colour-neighbour fraction over its White floors (the Black
    floors are their mirrors, with the same index)."""
    prot = dataclasses.replace(protocol, preset=preset)
    return {p: _mean_index(benchmark.cell_settings(prot, rho, WHITE, p.cluster_scale)[0].pattern) for p in points}


def group_batch(protocol: benchmark.Protocol, preset: Preset, points: list[Point], rho: float):
    """Settings, run keys and per-run communication ranges of a group's cells, flat, in the
    order points x colours x settings; with the clustering index of each point's floors."""
    settings, keys, comm, index = [], [], [], {}
    prot = dataclasses.replace(protocol, preset=preset)
    for p in points:
        for dom in COLOURS:
            s, k = benchmark.cell_settings(prot, rho, dom, p.cluster_scale)
            settings.append(s)
            keys.append(k)
            comm.append(np.full(protocol.settings, p.comm_range, np.float32))
            if dom == WHITE:
                index[p] = _mean_index(s.pattern)
    cat = lambda *xs: jnp.concatenate(xs)
    return jax.tree_util.tree_map(cat, *settings), jnp.concatenate(keys), np.concatenate(comm), index


def _mean_index(patterns) -> float:
    return float(np.mean([arena.same_colour_neighbours(x) for x in np.asarray(patterns)]))


def run_group(entry: Entry, protocol: benchmark.Protocol, preset: Preset, points: list[Point], rho: float,
              batch, execution: devices.Execution | None = None) -> dict:
    """One kernel call: every cell of a group for one row; {(point, colour): cell arrays}."""
    settings, keys, comm, _ = batch
    b = keys.shape[0]
    mp = None
    if entry.genome is not None:
        mp = jnp.broadcast_to(jnp.asarray(entry.genome), (b,) + np.shape(entry.genome))
    res = simulate(entry.mechanism, settings, keys, preset.config, preset.params, protocol.duration,
                   mech_params=mp, early_stop=True, execution=execution, run_params=dict(comm_range=comm))
    res = jax.tree_util.tree_map(np.asarray, res)
    out, s = {}, protocol.settings
    for i, (p, dom) in enumerate(itertools.product(points, COLOURS)):
        out[p, dom] = {f.name: getattr(res, f.name)[i * s:(i + 1) * s] for f in dataclasses.fields(res)}
    return out


def row(entry: Entry, point: Point, preset: Preset, rho: float, dominant: str, cell: dict, index: float,
        duration: float | None = None) -> dict:
    """A tidy CSV row of one cell; with the runs' `duration`, also the Kaplan-Meier
    restricted mean and median of its consensus times, the runs without a consensus
    censored at the duration (analysis.scaling.km_summary)."""
    s = metrics.summarize(cell["consensus_time"], cell["exit"])
    km = {} if duration is None else scaling.km_summary(cell["consensus_time"], duration)
    return dict(mechanism=entry.name, varied=point.varied, comm_range=point.comm_range, n_robots=point.n_robots,
                queue_size=point.queue_size, cluster_scale=point.cluster_scale,
                arena_size=round(float(preset.params.arena_size), 6), grid_tiles=preset.config.grid_tiles,
                same_colour_neighbours=round(index, 4), rho=validate_difficulty(rho), dominant=dominant,
                settings=s["settings"], mean_consensus_time=s["mean_consensus_time"],
                exit_probability=s["exit_probability"], consensus_fraction=s["consensus_fraction"],
                restricted_mean_consensus_time=km.get("restricted_mean", ""),
                km_median_consensus_time=km.get("median", ""))
