"""Neighbour lists for the proximity rays, the contact solver and the broadcast (SimConfig.neighbour_slots, comm_slots).

The rays of robot i can only hit a robot whose centre lies within ray_range +
robot_radius of i. A list keeps, per robot, the first M robots (ascending index)
within that reach plus a skin at the time it was built; while no robot has moved more
than skin / 2 since then, every robot within reach is on its list, so the rays traced
against the list give the same hits within range as against all robots (see
sensors.proximity for what may differ beyond it). A list is rebuilt when a robot has
moved further, and the all-pairs rays are used instead while a list overflowed (a
robot had more than M robots within reach + skin), so the outcomes never depend on M.
The contact solver (body_model "contact") uses the same lists while every robot is
within (reach + skin - 2 robot_radius) / 2 of its anchor, which keeps every pair in
contact on them, and all pairs otherwise.

The lists are built from all pairs (`build`, N^2 distances per swarm) or from a cell
list (`build_grid`, SimConfig.neighbour_cells): robots binned into cells of at least the
lists' radius, each robot's candidates from its own and the eight adjacent cells, sorted
by index, so the same lists in O(N) per swarm. The broadcast (SimConfig.comm_slots)
builds lists of the robots within comm_range from its own cell list at every round, and
delivers over them (messaging.deliver_listed). Every path falls back to all pairs for a
batch whose lists or cells overflow, so no neighbour is ever lost.

Since the simulator traces the rays against the robots within reach only
(the CPU form of `backend.Forms.nearest_hits`), which needs no list, the lists no longer
pay for the rays at any swarm size measured (20-200 robots, docs/devices.md); they restrict the
contact solver's pairs too.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from cdmjax.swarm.layout import trailing


@struct.dataclass
class Near:
    """Every robot's neighbour list.

    Attributes:
        idx: (N, M, *batch) int32 robot indices, ascending, the robot's own index in
            unused slots.
        valid: (N, M, *batch) bool, the slot holds a neighbour.
        anchor: (N, 2, *batch) positions the list was built at.
        overflow: (*batch) bool, some robot had more than M robots within reach.
    """

    idx: jnp.ndarray
    valid: jnp.ndarray
    anchor: jnp.ndarray
    overflow: jnp.ndarray


def build(position: jnp.ndarray, radius, slots: int) -> Near:
    """Lists of the first `slots` robots within `radius` of each robot, position (N, 2, *batch)."""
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


def build_grid(position: jnp.ndarray, radius, slots: int, arena_size, cells: int, capacity: int) -> Near:
    """The lists of `build` from a cell list: the same lists, O(N) work per swarm.

    The arena is cut into cells x cells squares of side arena_size / cells; each robot's
    candidates are the robots of its own and the eight adjacent cells, at most `capacity`
    per cell, and its list the first `slots` of them within `radius`, in ascending index
    (a sort of its candidates), as `build` has them. Where that could miss a robot (a
    cell holds more than `capacity` robots, or a cell is narrower than `radius`),
    `overflow` is set, as for a list that overflowed, so that the caller uses all pairs
    for that swarm. `cells` and `capacity` are static; `radius` and `arena_size` may be
    traced."""
    n, batch = position.shape[0], position.shape[2:]
    flat = position.reshape(n, 2, -1)  # (N, 2, B)
    b = flat.shape[2]
    px, py = flat[:, 0], flat[:, 1]  # (N, B)
    side = arena_size / cells
    cx = jnp.clip(jnp.floor(px / side), 0, cells - 1).astype(jnp.int32)
    cy = jnp.clip(jnp.floor(py / side), 0, cells - 1).astype(jnp.int32)
    cell = cx * cells + cy  # (N, B)
    own = jnp.arange(n, dtype=jnp.int32)[:, None]
    by_cell = jnp.sort(cell * n + own, axis=0) % n  # (N, B): robots sorted by cell, then index
    count = jnp.zeros((cells * cells, b), jnp.int32).at[cell, jnp.arange(b)[None]].add(1)  # (C, B)
    first = jnp.cumsum(count, axis=0) - count  # (C, B): where a cell's robots start in by_cell
    # candidates: (N, 9, capacity, B) robot indices of the 3 x 3 cells around each robot
    d = jnp.array([-1, 0, 1], jnp.int32)
    kx, ky = cx[:, None, None] + d[:, None, None], cy[:, None, None] + d[None, :, None]  # (N, 3, 3, B)
    inside = (kx >= 0) & (kx < cells) & (ky >= 0) & (ky < cells)
    k = jnp.where(inside, kx * cells + ky, 0).reshape(n, 9, b)
    col = jnp.arange(b)[None, None]
    start, held = first[k, col], jnp.where(inside.reshape(n, 9, b), count[k, col], 0)  # (N, 9, B)
    slot = jnp.arange(capacity, dtype=jnp.int32)[None, None, :, None]
    pos_in = jnp.minimum(start[:, :, None] + slot, n - 1)  # (N, 9, capacity, B)
    cand = by_cell[pos_in.reshape(-1, b), jnp.arange(b)[None]].reshape(n, 9 * capacity, b)
    present = (slot < held[:, :, None]).reshape(n, 9 * capacity, b)
    dx = px[:, None] - jnp.take_along_axis(px[:, None], cand, axis=0)
    dy = py[:, None] - jnp.take_along_axis(py[:, None], cand, axis=0)
    close = present & (dx * dx + dy * dy <= radius * radius) & (cand != own[:, None])
    ordered = jnp.sort(jnp.where(close, cand, n), axis=1)[:, :slots]  # ascending index, n: none
    n_close = jnp.sum(close, axis=1)  # (N, B)
    m = jnp.arange(slots, dtype=jnp.int32)[None, :, None]
    idx = jnp.where(ordered < n, ordered, own[:, None]).astype(jnp.int32)
    overflow = jnp.any(n_close > slots, axis=0) | jnp.any(count > capacity, axis=0) | (side < radius)
    return Near(idx=idx.reshape((n, slots) + batch), valid=(m < n_close[:, None]).reshape((n, slots) + batch),
                anchor=position, overflow=overflow.reshape(batch))


def lists(position: jnp.ndarray, params, config) -> Near:
    """The lists a SimConfig asks for: from all pairs (`build`) or, with
    config.neighbour_cells > 0, from a cell list of that many cells per side
    (`build_grid`); the same lists either way wherever the cell list does not overflow."""
    r = radius(params, config.neighbour_skin)
    if config.neighbour_cells:
        return build_grid(position, r, config.neighbour_slots, params.arena_size, config.neighbour_cells,
                          config.neighbour_cell_capacity)
    return build(position, r, config.neighbour_slots)


def ray_reach(params):
    """How far from a robot's centre another robot's centre can be for a ray to hit it."""
    return params.ray_range + params.robot_radius


def radius(params, skin):
    """The lists' radius: the rays' reach plus the skin."""
    return ray_reach(params) + skin


def fresh(near: Near, position: jnp.ndarray, margin) -> jnp.ndarray:
    """Scalar bool: no robot of the whole batch has moved more than `margin` since the
    lists were built; with margin (list radius - d) / 2 the lists still hold every pair
    within d (d = ray_reach: margin skin / 2)."""
    d = position - near.anchor
    return jnp.all(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] <= margin ** 2)


def offsets(position: jnp.ndarray, near: Near):
    """(rx, ry), each (N, M, *batch): the centre of each listed neighbour relative to
    its robot (like sensors.pair_offsets over the list's slots)."""
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    cx = jnp.take_along_axis(px[:, None], near.idx, axis=0)
    cy = jnp.take_along_axis(py[:, None], near.idx, axis=0)
    return cx - px[:, None], cy - py[:, None]
