"""Robot sensors: five proximity rays (ray-disc and ray-wall intersection) and the ground sensor.

Arrays follow the kernel's layout (cdmjax/swarm/layout.py): robot axis first, then per-robot
axes (the x/y component, the ray), then any batch axes of independent swarms.
"""

from __future__ import annotations

import jax.numpy as jnp

from cdmjax.swarm import backend, neighbours
from cdmjax.swarm.neighbours import pair_offsets, pairwise_sq_distance  # noqa: F401  (sensors' API too)
from cdmjax.config import ModelParams
from cdmjax.swarm.layout import off_diagonal, trailing
from cdmjax.swarm.numerics import sincos

_FAR = 1e6


@backend.shared()
def ray_directions(sin_h, cos_h, sin_a, cos_a):
    """(dx, dy), each (R, N, *batch): the rays' unit directions, the headings (sin_h,
    cos_h (N, *batch)) turned by the ray angles (sin_a, cos_a (R, 1...))."""
    return cos_h[None] * cos_a - sin_h[None] * sin_a, sin_h[None] * cos_a + cos_h[None] * sin_a


def _pairs(rx, ry, radius):
    """(rx, ry, c2): robot j's centre relative to robot i and c2 = |r|^2 - radius^2, (1, i, j, *batch)."""
    return rx, ry, (rx * rx + ry * ry - radius**2)[None]


@backend.shared()
def robot_offsets(position, radius):
    """`_pairs` of every robot j against every robot i (the rays' targets when they are traced against all robots)."""
    return _pairs(*pair_offsets(position), radius)


def proximity(position: jnp.ndarray, heading: jnp.ndarray, params: ModelParams, heading_sincos=None, near=None):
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
    Returns:
        distance: (N, R, *batch) distance from the robot centre to the nearest wall or
            other robot body along each ray (a large number when nothing is in range).
        detected: (N, *batch) bool, any ray hits within `params.ray_range`.
        nearest: (N, *batch) int32 index of the ray with the nearest hit.

    The rays' directions and the pair offsets are shared values of the step
    (`backend.shared`: XLA:CPU recomputed them inside the (R, N, N, *batch) intersection,
    for every pair and every ray), the hits by `backend.nearest_hits` (the CPU's form traces each ray against the robots
    within reach only: the same `detected`, the same distances within ray_range and
    `nearest` where detected; a distance beyond ray_range may be larger, as with `near`).
    """
    n, nb = position.shape[0], heading.ndim - 1
    sin_h, cos_h = sincos(heading) if heading_sincos is None else heading_sincos
    # Ray directions (R, N, *batch): heading rotated by each ray angle.
    sin_a, cos_a = (trailing(f(params.ray_angles), 1 + nb) for f in (jnp.sin, jnp.cos))

    dx, dy = ray_directions(sin_h, cos_h, sin_a, cos_a)
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    size = params.arena_size

    # Walls x = 0, x = L, y = 0, y = L.
    def wall(p, d):
        return jnp.where(d > 1e-9, (size - p) / jnp.where(d > 1e-9, d, 1.0),
                         jnp.where(d < -1e-9, -p / jnp.where(d < -1e-9, d, 1.0), _FAR))

    d_wall = jnp.minimum(wall(px[None], dx), wall(py[None], dy))  # (R, N, *batch)

    # Other robots: |p + s d - c| = r  ->  s = b - sqrt(b^2 - c2), b = d.(c - p); j runs
    # over all robots, or over the listed neighbours.
    def trace(rx, ry, c2, others):  # the hits (R, i, j, *batch) of rays dx, dy (R, i, *batch) on robots j
        b = dx[:, :, None] * rx[None] + dy[:, :, None] * ry[None]
        disc = b * b - c2
        s = jnp.where(c2 < 0, 0.0, b - jnp.sqrt(jnp.maximum(disc, 0.0)))
        return jnp.where(others[None] & (disc >= 0) & ((b > 0) | (c2 < 0)), s, _FAR)

    # The walls' minimum is taken in each branch of the CPU's form: outside it, XLA fused the
    # walls into the reductions over rays below and ran them lane by lane (20 x the time).
    def all_pairs():  # (R, N, *batch): the walls and the nearest robot hit of every ray
        if near is None:
            others = off_diagonal(n, nb)
            rx, ry, c2 = robot_offsets(position, params.robot_radius)
        else:
            (rx, ry), others = neighbours.offsets(position, near), near.valid
            rx, ry, c2 = _pairs(rx, ry, params.robot_radius)
        return jnp.minimum(d_wall, jnp.min(trace(rx, ry, c2, others), axis=2))

    if near is None:
        distance = backend.nearest_hits(position, neighbours.ray_reach(params), params.robot_radius, trace, all_pairs,
                                        d_wall)
    else:
        distance = all_pairs()
    detected = jnp.any(distance <= params.ray_range, axis=0)
    nearest = jnp.argmin(distance, axis=0).astype(jnp.int32)
    return jnp.moveaxis(distance, 0, 1), detected, nearest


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


@backend.shared()
def ground(position: jnp.ndarray, pattern: jnp.ndarray, params: ModelParams) -> jnp.ndarray:
    """Ground sensor g: colour of the tile under each robot centre (int32, 1 White, 0 Black).

    position (N, 2, *batch), pattern (G, G, *batch) -> (N, *batch).
    """
    g = pattern.shape[0]
    tile = params.arena_size / g
    idx = jnp.clip(jnp.floor(position / tile).astype(jnp.int32), 0, g - 1)
    return backend.tiles(pattern, idx[:, 0], idx[:, 1])


