"""Robot sensors: five proximity rays (ray-disc and ray-wall intersection) and the ground sensor.

Arrays follow the kernel's layout (cdmjax/swarm/layout.py): robot axis first, then per-robot
axes (the x/y component, the ray), then any batch axes of independent swarms.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cdmjax.swarm import neighbours, trig
from cdmjax.config import ModelParams
from cdmjax.swarm.layout import off_diagonal, once, trailing

_FAR = 1e6


def proximity(position: jnp.ndarray, heading: jnp.ndarray, params: ModelParams, heading_sincos=None, near=None,
              live=None, reach_only: bool = False):
    """Nearest hit along each proximity ray of every robot of a swarm.

    Args:
        position: (N, 2, *batch) robot centres.
        heading: (N, *batch) headings.
        heading_sincos: (sin, cos) of `heading` when already known (the simulator keeps
            them in its state), else computed here.
        near: neighbour lists (neighbours.Near) holding every robot within reach, to
            trace the rays against them instead of all robots: every distance within
            ray_range, `detected`, and `nearest` where detected are the same; a
            distance beyond ray_range may be larger (a far robot not listed), so
            `nearest` of a robot that detects nothing may differ (it is not used then).
        live: `layout.once`'s predicate (a traced true; the simulator passes its `t >= 0`):
            the rays' directions and the pair offsets are then computed once and stored.
            XLA otherwise recomputed them inside the (R, N, N, *batch) intersection, for
            every pair and every ray; None computes them inline. Same values either way.
        reach_only: (static) trace each ray against the robots within its reach only
            (`_within_reach`, at most REACH_SLOTS a robot; all pairs in a batch where a
            robot has more): the same `detected`, the same distances within ray_range
            and `nearest` where detected; a distance beyond ray_range may be larger (as
            with `near`). The simulator traces its rays so.
    Returns:
        distance: (N, R, *batch) distance from the robot centre to the nearest wall or
            other robot body along each ray (a large number when nothing is in range).
        detected: (N, *batch) bool, any ray hits within `params.ray_range`.
        nearest: (N, *batch) int32 index of the ray with the nearest hit.
    """
    n, nb = position.shape[0], heading.ndim - 1
    sin_h, cos_h = trig.sincos(heading) if heading_sincos is None else heading_sincos
    # Ray directions (R, N, *batch): heading rotated by each ray angle.
    sin_a, cos_a = (trailing(f(params.ray_angles), 1 + nb) for f in (jnp.sin, jnp.cos))

    def directions(sin_h, cos_h, sin_a, cos_a):
        return cos_h[None] * cos_a - sin_h[None] * sin_a, sin_h[None] * cos_a + cos_h[None] * sin_a

    dx, dy = once(live, directions, sin_h, cos_h, sin_a, cos_a)
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    size = params.arena_size

    # Walls x = 0, x = L, y = 0, y = L.
    def wall(p, d):
        return jnp.where(d > 1e-9, (size - p) / jnp.where(d > 1e-9, d, 1.0),
                         jnp.where(d < -1e-9, -p / jnp.where(d < -1e-9, d, 1.0), _FAR))

    d_wall = jnp.minimum(wall(px[None], dx), wall(py[None], dy))  # (R, N, *batch)

    # Other robots: |p + s d - c| = r  ->  s = b - sqrt(b^2 - c2), b = d.(c - p); j runs
    # over all robots, or over the listed neighbours.
    def pairs(rx, ry, radius):
        return rx, ry, (rx * rx + ry * ry - radius**2)[None]  # (1, i, j, *batch)

    def trace(rx, ry, c2, others):  # the hits (R, i, j, *batch) of rays dx, dy (R, i, *batch) on robots j
        b = dx[:, :, None] * rx[None] + dy[:, :, None] * ry[None]
        disc = b * b - c2
        s = jnp.where(c2 < 0, 0.0, b - jnp.sqrt(jnp.maximum(disc, 0.0)))
        return jnp.where(others[None] & (disc >= 0) & ((b > 0) | (c2 < 0)), s, _FAR)

    # The walls' minimum is taken in each branch of `_within_reach`: outside it, XLA fused the
    # walls into the reductions over rays below and ran them lane by lane (20 x the time).
    def all_pairs():  # (R, N, *batch): the walls and the nearest robot hit of every ray
        if near is None:
            others = off_diagonal(n, nb)
            rx, ry, c2 = once(live, lambda p, r: pairs(*pair_offsets(p), r), position, params.robot_radius)
        else:
            (rx, ry), others = neighbours.offsets(position, near), near.valid
            rx, ry, c2 = pairs(rx, ry, params.robot_radius)
        return jnp.minimum(d_wall, jnp.min(trace(rx, ry, c2, others), axis=2))

    if near is None and reach_only:
        distance = _within_reach(position, params, trace, all_pairs, d_wall, live)
    else:
        distance = all_pairs()
    detected = jnp.any(distance <= params.ray_range, axis=0)
    nearest = jnp.argmin(distance, axis=0).astype(jnp.int32)
    return jnp.moveaxis(distance, 0, 1), detected, nearest


REACH_SLOTS = 3  # robots within reach that `reach_only` traces a robot's rays against
# How far beyond the rays' reach (m) a robot still counts as within it, so that one
# further away cannot give a hit within ray_range whatever float32 rounds (~1e-7 m).
_REACH_MARGIN = 1e-3


def _within_reach(position, params: ModelParams, trace, all_pairs, d_wall, live):
    """Every ray's distance to the nearest wall (`d_wall`) or robot, (R, N, *batch),
    traced only against the robots within reach of each robot, or `all_pairs()` for a
    batch where one has more than REACH_SLOTS of them.

    A hit at distance s along a ray lies on the body of a robot whose centre is within
    s + robot_radius, so robots beyond ray_range + robot_radius give hits beyond
    ray_range only; they are left out (their hits read _FAR). Those within reach are
    the set bits of int32 masks, one per 32 robots; the lowest, next and highest set
    bits are the slots, traced by `trace` on offsets computed as all pairs compute them,
    so a hit within ray_range is the same float. At 20 robots a robot has one within
    reach 15 % of the time, two 0.7 %, three 1e-4, and four never in 430 k polls.
    """
    n, nb = position.shape[0], position.ndim - 2
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    ids = trailing(jnp.arange(n, dtype=jnp.int32), nb)
    reach2 = (neighbours.ray_reach(params) + _REACH_MARGIN) ** 2

    def within(px, py):  # one robot j at a time, elementwise over (i, *batch): no (N, N) array
        words = []
        for first in range(0, n, 32):
            bits = jnp.zeros(px.shape, jnp.int32)
            for j in range(first, min(n, first + 32)):
                rx, ry = px[j][None] - px, py[j][None] - py
                bits = bits | (((rx * rx + ry * ry <= reach2) & (ids != j)).astype(jnp.int32) << (j - first))
            words.append(bits)
        return words

    # only the masks: with the slots as outputs too, XLA copied the loop into each
    words = once(live, within, px, py)
    count = functools.reduce(jnp.add, [jax.lax.population_count(w) for w in words])
    low = _bit_index(words)
    rest = [jnp.where(low // 32 == k, w & (w - 1), w) for k, w in enumerate(words)]  # the lowest bit cleared
    slots = [low, _bit_index(rest), _bit_index(words, highest=True)]  # robot indices; past the count masked

    def centres(slots, px, py):  # each slot's centre, by selects over j (a gather is a scalar load a robot)
        out = []
        for j_k in slots:
            cx, cy = px, py
            for j in range(n):
                cx, cy = jnp.where(j_k == j, px[j][None], cx), jnp.where(j_k == j, py[j][None], cy)
            out.append((cx, cy))
        return out

    def few():
        picked = once(live, centres, slots, px, py)
        rx = jnp.stack([cx - px for cx, _ in picked], axis=1)  # (i, slot, *batch), as pair_offsets
        ry = jnp.stack([cy - py for _, cy in picked], axis=1)
        c2 = (rx * rx + ry * ry - params.robot_radius**2)[None]
        others = trailing(jnp.arange(REACH_SLOTS), nb)[None] < count[:, None]
        return jnp.minimum(d_wall, jnp.min(trace(rx, ry, c2, others), axis=2))

    return jax.lax.cond(jnp.all(count <= REACH_SLOTS), few, all_pairs)


def _bit_index(words, highest: bool = False):
    """Index of the lowest (or highest) set bit of the int32 masks `words` (32 bits each,
    lowest first), elementwise; 32 * len(words) where none is set."""
    out = jnp.full(words[0].shape, 32 * len(words), jnp.int32)
    for k in (range(len(words)) if highest else reversed(range(len(words)))):
        w = words[k]
        out = jnp.where(w != 0, 32 * k + 31 - jax.lax.clz(w if highest else w & -w), out)
    return out


def ir_readings(distance: jnp.ndarray, params: ModelParams) -> jnp.ndarray:
    """Graded IR readings in [0, 1] from ray distances (any shape): 1 at contact (a hit at
    the body's edge, robot_radius from the centre, or closer), falling linearly to 0 at
    `params.ray_range` and beyond. The e-puck's 8 IR sensors read a graded, roughly
    monotone signal of the distance; cdmjax's 5 rays give it this simplest form."""
    span = params.ray_range - params.robot_radius
    return jnp.clip((params.ray_range - distance) / span, 0.0, 1.0)


def vector_reading(distance: jnp.ndarray, params: ModelParams):
    """The original ARGoS avoidance's reading of the rays (SimConfig.vector_avoidance).

    The readings summed as vectors along their rays, divided by the number of rays (as
    the ARGoS controller averages its sensors), give the obstacle vector (x ahead, y to
    the left). The robot may go on when that vector lies within avoid_straight_angle
    of straight ahead and is shorter than avoid_delta (a zero vector, nothing in range,
    counts as straight ahead); otherwise it pivots away from it: clockwise (-1) when
    the vector's angle, atan2(y, x) in (-pi, pi], is positive, else anticlockwise (+1).

    Args:
        distance: (N, R, *batch) ray distances, as `proximity` returns them.
    Returns:
        avoid: (N, *batch) bool, the robot pivots.
        pivot: (N, *batch) int32, +1 anticlockwise or -1 clockwise.
    """
    nb = distance.ndim - 2
    v = ir_readings(distance, params)
    x = jnp.mean(v * trailing(jnp.cos(params.ray_angles), nb), axis=1)
    y = jnp.mean(v * trailing(jnp.sin(params.ray_angles), nb), axis=1)
    ahead = jnp.abs(y) <= jnp.tan(params.avoid_straight_angle) * x
    avoid = ~(ahead & (x * x + y * y < params.avoid_delta**2))
    positive_angle = (y > 0) | ((y == 0) & (x < 0))
    return avoid, jnp.where(positive_angle, -1, 1).astype(jnp.int32)


def ground(position: jnp.ndarray, pattern: jnp.ndarray, params: ModelParams) -> jnp.ndarray:
    """Ground sensor g: colour of the tile under each robot centre (int32, 1 White, 0 Black).

    position (N, 2, *batch), pattern (G, G, *batch) -> (N, *batch).
    """
    g = pattern.shape[0]
    tile = params.arena_size / g
    idx = jnp.clip(jnp.floor(position / tile).astype(jnp.int32), 0, g - 1)
    ix, iy = idx[:, 0], idx[:, 1]  # (N, *batch)
    if g > 31:  # rows do not fit in an int32 bit mask: gather
        table = pattern.reshape((g * g,) + pattern.shape[2:])
        return jnp.take_along_axis(table, ix * g + iy, axis=0).astype(jnp.int32)
    # Each row as a bit mask, the robot's row picked by G selects, its tile by a shift:
    # elementwise over the batch, where a gather would be one scalar load per robot.
    # The masks depend on the pattern only; XLA hoists them out of a rollout's loop.
    nb = pattern.ndim - 2
    rows = jnp.sum(pattern.astype(jnp.int32) << trailing(jnp.arange(g, dtype=jnp.int32), nb)[None], axis=1)
    row = jnp.zeros_like(ix)
    for r in range(g):
        row = jnp.where(ix == r, rows[r][None], row)
    return (row >> iy) & 1


def pair_offsets(position: jnp.ndarray):
    """(rx, ry), each (N, N, *batch): centre of robot j relative to robot i, position (N, 2, *batch)."""
    return (position[None, :, 0] - position[:, None, 0], position[None, :, 1] - position[:, None, 1])


def pairwise_sq_distance(position: jnp.ndarray) -> jnp.ndarray:
    """(N, N, *batch) squared centre distances of position (N, 2, *batch)."""
    rx, ry = pair_offsets(position)
    return rx * rx + ry * ry
