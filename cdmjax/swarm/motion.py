"""Random-walk motion routine: straight motion, rotation, obstacle avoidance, unstuck (Fig. 2b)."""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from cdmjax.config import ModelParams, SimConfig
from cdmjax.swarm import backend, neighbours
from cdmjax.swarm.numerics import pick, sincos, split_uniform
from cdmjax.swarm.rng import exponential
from cdmjax.swarm.layout import off_diagonal

STRAIGHT, ROTATE, AVOID, UNSTUCK = 0, 1, 2, 3


@struct.dataclass
class Body:
    """Pose of every robot: position (N, 2, *batch) in m, heading (N, *batch) in rad, and
    the heading's sin and cos (kept, not recomputed, by the proximity polls)."""

    position: jnp.ndarray
    heading: jnp.ndarray
    sin_heading: jnp.ndarray
    cos_heading: jnp.ndarray


@struct.dataclass
class Walk:
    """Random-walk state of every robot, (N, *batch) each.

    Attributes:
        mode: STRAIGHT, ROTATE, AVOID or UNSTUCK.
        straight_left, rotate_left: remaining straight / rotation time t_str, t_rot.
        turn_dir: +1/-1 rotation direction; target: avoidance target heading.
        zeta: unstuck buffer zeta.
        detected, nearest: the last proximity reading (any hit, index of the nearest
            ray), held between polls. With SimConfig.vector_avoidance: whether the
            robot pivots, and the pivot's direction (+1/-1; sensors.vector_reading).
    """

    mode: jnp.ndarray
    straight_left: jnp.ndarray
    rotate_left: jnp.ndarray
    turn_dir: jnp.ndarray
    target: jnp.ndarray
    zeta: jnp.ndarray
    detected: jnp.ndarray
    nearest: jnp.ndarray


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Wrap angles to [-pi, pi): `(a + pi) % (2 pi) - pi` in float32 (in the active backend's form)."""
    return backend.wrap_angle(a)


def ray_angle(params: ModelParams, ray: jnp.ndarray) -> jnp.ndarray:
    """params.ray_angles[ray] (ray in [0, R)), by selects (elementwise; a gather is one
    scalar load per robot)."""
    return pick(params.ray_angles, ray)


def transition(walk: Walk, u, heading, params: ModelParams, config: SimConfig) -> Walk:
    """The walk's transitions for one step.

    `u` (N, *batch) is the one uniform each robot may spend on a transition this step
    (at most one transition happens per robot and step)."""
    motion, detected = walk.mode, walk.detected
    coin, u2 = split_uniform(u)
    if config.vector_avoidance:
        return _walk_transition(walk, u, coin, u2, params)

    # STRAIGHT: obstacle -> AVOID, away from the nearest hit (or, with avoid_from_heading,
    # from the heading), offset U[-a, a].
    to_avoid = (motion == STRAIGHT) & detected
    ray = ray_angle(params, walk.nearest)
    offset = (2 * u - 1) * params.avoid_offset
    away = heading + jnp.pi + offset if config.avoid_from_heading else heading + ray + jnp.pi + offset
    target = jnp.where(to_avoid, wrap_angle(away), walk.target)
    # STRAIGHT: time up -> ROTATE for U[0, rotation_max) in a random direction.
    to_rotate = (motion == STRAIGHT) & ~detected & (walk.straight_left <= 0)
    # ROTATE: time up -> STRAIGHT with a fresh Exp(straight_mean) time.
    rot_done = (motion == ROTATE) & (walk.rotate_left <= 0)
    # AVOID: zeta < 0 -> UNSTUCK; turned to within tolerance -> STRAIGHT (time kept).
    in_avoid = motion == AVOID
    to_unstuck = in_avoid & (walk.zeta < 0)
    diff = wrap_angle(walk.target - heading)
    avoid_done = in_avoid & ~to_unstuck & (jnp.abs(diff) < params.avoid_tolerance)
    # UNSTUCK: nothing detected -> STRAIGHT.
    unstuck_done = (motion == UNSTUCK) & ~detected

    motion = jnp.select(
        [to_avoid, to_rotate, rot_done | avoid_done | unstuck_done, to_unstuck],
        [AVOID, ROTATE, STRAIGHT, UNSTUCK], motion,
    )
    straight_left = jnp.where(rot_done, exponential(u, params.straight_mean), walk.straight_left)
    rotate_left = jnp.where(to_rotate, params.rotation_max * u2, walk.rotate_left)
    turn_dir = jnp.where(to_rotate | to_unstuck, coin, walk.turn_dir)
    return walk.replace(mode=motion, straight_left=straight_left, rotate_left=rotate_left,
                        turn_dir=turn_dir, target=target)


def _walk_transition(walk: Walk, u, coin, u2, params: ModelParams) -> Walk:
    """`transition` under vector avoidance: straight and rotation only, on their timers
    (the pivot, in `act`, overrides their motion without a state of its own)."""
    to_rotate = (walk.mode == STRAIGHT) & (walk.straight_left <= 0)
    rot_done = (walk.mode == ROTATE) & (walk.rotate_left <= 0)
    mode = jnp.where(to_rotate, ROTATE, jnp.where(rot_done, STRAIGHT, walk.mode))
    return walk.replace(mode=mode,
                        straight_left=jnp.where(rot_done, exponential(u, params.straight_mean), walk.straight_left),
                        rotate_left=jnp.where(to_rotate, params.rotation_max * u2, walk.rotate_left),
                        turn_dir=jnp.where(to_rotate, coin, walk.turn_dir))


def act(walk: Walk, body: Body, params: ModelParams, config: SimConfig, near=None, search=None):
    """Apply one step of the current walk state to the bodies: (walk, body, stale).

    The contact solver (body_model "contact") finds the pairs in contact by the spatial
    layer's query (`search.contact_lists` of the rays' lists `near`; every pair without
    a `search`); `stale`, (*batch) bool, or None without lists, says where the lists may
    have missed a pair (the spatial layer then runs that swarm again)."""
    dt = config.dt
    motion, heading = walk.mode, body.heading
    straight = motion == STRAIGHT
    max_turn = params.turn_rate * dt
    diff = wrap_angle(walk.target - heading)
    turn = jnp.where(motion == AVOID, jnp.clip(diff, -max_turn, max_turn),
                     jnp.where(straight, 0.0, walk.turn_dir * max_turn))
    if config.vector_avoidance:  # pivot on one wheel: the other wheel at speed
        turn = jnp.where(walk.detected, walk.nearest * (params.speed / params.wheel_base * dt), turn)
    heading = wrap_angle(heading + turn)
    rotating = (motion == ROTATE) | (motion == AVOID)
    zeta = jnp.where(straight, jnp.minimum(walk.zeta + dt, params.zeta_max),
                     jnp.where(rotating, walk.zeta - dt, walk.zeta))
    sin_h, cos_h = sincos(heading)
    tick = 2 * dt if config.walk_timers_twice else dt  # the ARGoS code counts them down twice
    walk = walk.replace(zeta=zeta,
                        straight_left=jnp.where(straight, walk.straight_left - tick, walk.straight_left),
                        rotate_left=jnp.where(motion == ROTATE, walk.rotate_left - tick, walk.rotate_left))

    position = body.position
    if config.vector_avoidance:  # a pivoting robot's centre moves at half the wheel speed
        advance = jnp.where(walk.detected, 0.5 * params.speed * dt, jnp.where(straight, params.speed * dt, 0.0))
        proposed = position + advance[:, None] * jnp.stack([cos_h, sin_h], axis=1)
    else:
        step = params.speed * dt * jnp.stack([cos_h, sin_h], axis=1)
        proposed = position + jnp.where(straight[:, None], step, 0.0)
    r, size = params.robot_radius, params.arena_size
    stale = None
    if config.body_model == "overlap":
        inside = jnp.all((proposed >= r) & (proposed <= size - r), axis=1)
        position = jnp.where(inside[:, None], proposed, position)
    else:
        position = proposed
        for _ in range(config.contact_passes):
            lists, missed = (None, None) if search is None else search.contact_lists(near, position, params)
            position = resolve_contacts(position, params, lists)
            stale = missed if stale is None else stale | missed
    return walk, Body(position, heading, sin_h, cos_h), stale


def resolve_contacts(position: jnp.ndarray, params: ModelParams, near=None) -> jnp.ndarray:
    """Push overlapping bodies apart along their centre line, then keep them inside the walls.

    position (N, 2, *batch); `near`: neighbour lists holding every robot within contact
    distance, to test those pairs only (None: every pair)."""
    r, size = params.robot_radius, params.arena_size
    n, nb = position.shape[0], position.ndim - 2
    if near is None:
        rel = position[:, None] - position[None, :]  # (i, j, 2, *batch): i minus j
        others = off_diagonal(n, nb)
    else:  # (i, slot, 2, *batch): i minus its listed neighbour
        rx, ry = neighbours.offsets(position, near)
        rel, others = jnp.stack([-rx, -ry], axis=2), near.valid
    return jnp.clip(position + _push(rel, others, r), r, size - r)


def _push(rel, others, r):
    """(i, 2, *batch): the sum of the pushes on each robot i from the robots j it overlaps,
    rel (i, j, 2, *batch) its centre minus theirs, others (i, j, *batch) the pairs."""
    d = jnp.sqrt(rel[:, :, 0] * rel[:, :, 0] + rel[:, :, 1] * rel[:, :, 1] + 1e-12)
    overlap = jnp.where(others, jnp.maximum(2 * r - d, 0.0), 0.0)
    return jnp.sum((0.5 * overlap / d)[:, :, None] * rel, axis=1)
