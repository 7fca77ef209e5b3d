"""Cell lists and the neighbour lists built from them: the grid of the spatial layer
(cdmjax/swarm/spatial.py).

The rays of robot i can only hit a robot whose centre lies within ray_range +
robot_radius of i, and two bodies touch only within 2 robot_radius. A list keeps, per
robot, the first M robots (ascending index) within that reach plus a skin at the time
it was built; while no robot has moved more than skin / 2 since then, every robot
within reach is on its list, so the rays traced against the list give the same hits
within range as against all robots (see sensors.proximity for what may differ beyond
it), and the contact solver, while every robot is within (reach + skin - 2
robot_radius) / 2 of its anchor, the same pushes. The broadcast finds, at every round,
the senders within comm_range of each robot (`within`; messaging.deliver_heard).

Both come from a cell list (`within`): the arena cut into squares of at least the
search radius, robots sorted by cell, each robot's candidates the robots of its own and
the eight adjacent cells: O(N) work per swarm at constant density; the lists keep them
in ascending index (`build_grid`). Capacities are fixed (the robots a row of three
cells holds, the slots of a list); where one is exceeded, the swarm's `overflow` flag
says that a robot may be missing, and the spatial layer runs that swarm again with
larger ones.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from cdmjax.swarm import backend
from cdmjax.swarm.layout import trailing

@struct.dataclass
class Near:
    """Every robot's neighbour list.

    Attributes:
        idx: (N, M, *batch) int32 robot indices, ascending, the robot's own index in
            unused slots.
        valid: (N, M, *batch) bool, the slot holds a neighbour.
        anchor: (N, 2, *batch) positions the list was built at.
        overflow: (*batch) bool, some robot had more than M robots within the radius
            (or, from a cell list, a row of cells held more than its capacity).
    """

    idx: jnp.ndarray
    valid: jnp.ndarray
    anchor: jnp.ndarray
    overflow: jnp.ndarray


def build(position: jnp.ndarray, radius, slots: int) -> Near:
    """Lists of the first `slots` robots within `radius` of each robot, position (N, 2, *batch),
    from all pairs: the definition `build_grid`'s lists are tested against."""
    n, nb = position.shape[0], position.ndim - 2
    own = trailing(jnp.arange(n, dtype=jnp.int32), nb)  # (N, 1...)
    slot = trailing(jnp.arange(slots, dtype=jnp.int32), nb)[None]  # (1, M, 1...)
    px, py = position[:, 0], position[:, 1]

    # One robot j at a time, for all robots i at once: no (N, N) array is formed, and a
    # close j goes into slot count_i (ascending j), so the work is N * (N + N * M)
    # elementwise over the batch, in a loop of N short steps.
    def add(j, carry):
        idx, count = carry
        dx, dy = px - px[j][None], py - py[j][None]
        close = (dx * dx + dy * dy <= radius * radius) & (own != j)  # (N, *batch)
        idx = jnp.where(close[:, None] & (slot == count[:, None]), j, idx)
        return idx, count + close

    idx, count = jax.lax.fori_loop(0, n, add, (jnp.broadcast_to(own[:, None], (n, slots) + px.shape[1:]),
                                               jnp.zeros(px.shape, jnp.int32)))
    return Near(idx=idx.astype(jnp.int32), valid=slot < count[:, None], anchor=position,
                overflow=jnp.any(count > slots, axis=0))


def grid_cells(n_robots: int) -> int:
    """The most cells per side a cell list of a swarm of `n_robots` uses (static): about
    four cells per robot; the cells it uses follow the arena (`build_grid`)."""
    return max(3, math.ceil(2 * math.sqrt(n_robots)))


@backend.shared()
def cell_candidates(at, present, by_cell, px, py, sx, sy, radius, own, col):
    """(N, K, B) int32: each robot's candidates within `radius` (n, the swarm size, elsewhere).

    at, present: (N, K, B) the candidates' places in `by_cell` and whether each is one;
    by_cell: (N, B) the robots in cell order; px, py: (N, B) the robots' coordinates;
    sx, sy: the same in cell order; own (N, 1), col (1, B): the robots' and the swarms'
    indices. A robot is not its own candidate."""
    n = by_cell.shape[0]
    cand = by_cell[at, col[:, None]]
    dx, dy = px[:, None] - sx[at, col[:, None]], py[:, None] - sy[at, col[:, None]]
    return jnp.where(present & (dx * dx + dy * dy <= radius * radius) & (cand != own[:, None]), cand, n)


def within(position: jnp.ndarray, radius, arena_size, max_cells: int, capacity: int, member=None):
    """Each robot's robots within `radius`, from a cell list: (found, overflow).

    found: (N, 3 capacity, *batch) int32, the indices of the robots j != i within
    `radius` of robot i (among the `member` robots, (N, *batch) bool, all if None), each
    once, in no particular order, n (the swarm size) in the other entries. overflow:
    (*batch) bool, some robot may be missing (a row of three cells held more than
    `capacity` members, or a cell is narrower than `radius` after rounding).

    The arena is cut into c x c squares, c = min(max_cells, floor(arena_size / radius))
    (traced: the cells follow the arena), so that a cell is at least `radius` wide; the
    members are sorted by cell, and each robot's candidates are the members of the three
    rows of three cells around its own (consecutive in that order), at most `capacity`
    per row. `max_cells` and `capacity` are static; `radius` and `arena_size` may be
    traced. The candidates are a shared value of the step (`backend.shared`: on a CPU
    stored, where XLA recomputed their gathers in each of their consumers)."""
    n, batch = position.shape[0], position.shape[2:]
    flat = position.reshape(n, 2, -1)  # (N, 2, B)
    b = flat.shape[2]
    px, py = flat[:, 0], flat[:, 1]  # (N, B)
    inside = jnp.ones((n, b), bool) if member is None else member.reshape(n, b)
    cells = jnp.clip(jnp.floor(arena_size / radius), 1, max_cells).astype(jnp.int32)
    side = arena_size / cells
    cx = jnp.clip(jnp.floor(px / side), 0, cells - 1).astype(jnp.int32)
    cy = jnp.clip(jnp.floor(py / side), 0, cells - 1).astype(jnp.int32)
    own = jnp.arange(n, dtype=jnp.int32)[:, None]
    col = jnp.arange(b)[None]
    cell = jnp.where(inside, cx * cells + cy, max_cells * max_cells)  # the robots left out sort last
    by_cell = jnp.sort(cell * n + own, axis=0) % n  # (N, B): members sorted by cell, then index
    count = jnp.zeros((max_cells * max_cells, b), jnp.int32).at[cx * cells + cy, col].add(inside.astype(jnp.int32))
    through = jnp.cumsum(count, axis=0)  # (C^2, B): members in the cells up to each
    # the three rows around a robot's cell: cells (cx + d, lo..hi), consecutive in by_cell
    kx = cx[:, None] + jnp.array([-1, 0, 1], jnp.int32)[None, :, None]  # (N, 3, B)
    row = jnp.clip(kx, 0, cells - 1) * cells
    lo, hi = jnp.maximum(cy - 1, 0)[:, None], jnp.minimum(cy + 1, cells - 1)[:, None]
    start = through[row + lo, col[:, None]] - count[row + lo, col[:, None]]
    held = jnp.where((kx >= 0) & (kx < cells), through[row + hi, col[:, None]] - start, 0)  # (N, 3, B)
    slot = jnp.arange(capacity, dtype=jnp.int32)[None, None, :, None]
    at = jnp.minimum(start[:, :, None] + slot, n - 1).reshape(n, 3 * capacity, b)  # places in by_cell order
    present = (slot < held[:, :, None]).reshape(n, 3 * capacity, b)

    sx, sy = px[by_cell, col], py[by_cell, col]  # in by_cell order: a candidate's coordinates read at its place

    found = cell_candidates(at, present, by_cell, px, py, sx, sy, radius, own, col)
    overflow = jnp.any(held > capacity, axis=(0, 1)) | (side < radius)
    return found.reshape((n, 3 * capacity) + batch), overflow.reshape(batch)


def build_grid(position: jnp.ndarray, radius, slots: int, arena_size, max_cells: int, capacity: int) -> Near:
    """The lists of `build` from a cell list (`within`): the same lists, O(N) work per
    swarm. The robots within `radius` are inserted into the list in ascending index, the
    first `slots` kept, as `build` has them; where that could miss a robot (`within`'s
    overflow, or more than `slots` robots within `radius`), the swarm's
    `overflow` is set. `slots`: static."""
    n, batch = position.shape[0], position.shape[2:]
    found, crowded = within(position, radius, arena_size, max_cells, capacity)
    found = found.reshape(n, 3 * capacity, -1)
    own = jnp.arange(n, dtype=jnp.int32)[:, None]
    # Insertion into an ascending list, slot by slot (n: an empty slot): a candidate goes where it
    # keeps the order, the last entry falls off; an x of n changes nothing.
    def insert(k, lst):
        lower = [jnp.minimum(v, found[:, k]) for v in lst]
        return tuple(lower[:1] + [jnp.maximum(lst[m - 1], lower[m]) for m in range(1, slots)])

    idx = jnp.stack(jax.lax.fori_loop(0, 3 * capacity, insert, (jnp.full(found[:, 0].shape, n, jnp.int32),) * slots),
                    axis=1)
    n_close = jnp.sum(found < n, axis=1)  # (N, B)
    m = jnp.arange(slots, dtype=jnp.int32)[None, :, None]
    overflow = jnp.any(n_close > slots, axis=0).reshape(batch) | crowded
    return Near(idx=jnp.where(idx < n, idx, own[:, None]).reshape((n, slots) + batch),
                valid=(m < n_close[:, None]).reshape((n, slots) + batch), anchor=position, overflow=overflow)


def pair_offsets(position: jnp.ndarray):
    """(rx, ry), each (N, N, *batch): centre of robot j relative to robot i, position (N, 2, *batch)."""
    return (position[None, :, 0] - position[:, None, 0], position[None, :, 1] - position[:, None, 1])


def pairwise_sq_distance(position: jnp.ndarray) -> jnp.ndarray:
    """(N, N, *batch) squared centre distances of position (N, 2, *batch)."""
    rx, ry = pair_offsets(position)
    return rx * rx + ry * ry


def ray_reach(params):
    """How far from a robot's centre another robot's centre can be for a ray to hit it."""
    return params.ray_range + params.robot_radius


def radius(params, skin):
    """The lists' radius: the rays' reach plus the skin."""
    return ray_reach(params) + skin


def fresh_runs(near: Near, position: jnp.ndarray, margin) -> jnp.ndarray:
    """(*batch) bool: no robot of the swarm has moved more than `margin` since its lists
    were built; with margin (list radius - d) / 2 the lists still hold every pair within
    d (d = ray_reach: margin skin / 2); False for every swarm where margin < 0."""
    d = position - near.anchor
    return jnp.all(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= margin ** 2, axis=0) & (margin >= 0)


def fresh(near: Near, position: jnp.ndarray, margin) -> jnp.ndarray:
    """Scalar bool: `fresh_runs` of every swarm of the batch."""
    return jnp.all(fresh_runs(near, position, margin))


def offsets(position: jnp.ndarray, near: Near):
    """(rx, ry), each (N, M, *batch): the centre of each listed neighbour relative to
    its robot (like sensors.pair_offsets over the list's slots)."""
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    cx = jnp.take_along_axis(px[:, None], near.idx, axis=0)
    cy = jnp.take_along_axis(py[:, None], near.idx, axis=0)
    return cx - px[:, None], cy - py[:, None]
