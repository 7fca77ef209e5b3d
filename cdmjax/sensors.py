"""Robot sensors: five proximity rays (ray-disc and ray-wall intersection) and the ground sensor."""

from __future__ import annotations

import jax.numpy as jnp

from cdmjax.config import ModelParams

_FAR = 1e6


def proximity(position: jnp.ndarray, heading: jnp.ndarray, params: ModelParams):
    """Nearest hit along each proximity ray of every robot of one swarm.

    Args:
        position: (N, 2) robot centres.
        heading: (N,) headings.
    Returns:
        distance: (N, R) distance from the robot centre to the nearest wall or other
            robot body along each ray (a large number when nothing is in range).
        detected: (N,) bool, any ray hits within `params.ray_range`.
        nearest: (N,) int32 index of the ray with the nearest hit.
    """
    n = position.shape[0]
    angle = heading[:, None] + params.ray_angles[None, :]
    dx, dy = jnp.cos(angle), jnp.sin(angle)  # (N, R)
    px, py = position[:, 0:1], position[:, 1:2]
    size = params.arena_size

    # Walls x = 0, x = L, y = 0, y = L.
    def wall(p, d):
        return jnp.where(d > 1e-9, (size - p) / jnp.where(d > 1e-9, d, 1.0),
                         jnp.where(d < -1e-9, -p / jnp.where(d < -1e-9, d, 1.0), _FAR))

    d_wall = jnp.minimum(wall(px, dx), wall(py, dy))

    # Other robots: |p + s d - c| = r  ->  s = b - sqrt(b^2 - c2), b = d.(c - p).
    rel = position[None, :, :] - position[:, None, :]  # (N, N, 2): j relative to i
    b = dx[:, :, None] * rel[:, None, :, 0] + dy[:, :, None] * rel[:, None, :, 1]  # (N, R, N)
    c2 = jnp.sum(rel**2, axis=-1) - params.robot_radius**2  # (N, N)
    disc = b**2 - c2[:, None, :]
    s = jnp.where(c2[:, None, :] < 0, 0.0, b - jnp.sqrt(jnp.maximum(disc, 0.0)))
    other = ~jnp.eye(n, dtype=bool)[:, None, :]
    valid = other & (disc >= 0) & ((b > 0) | (c2[:, None, :] < 0))
    d_robot = jnp.min(jnp.where(valid, s, _FAR), axis=-1)

    distance = jnp.minimum(d_wall, d_robot)
    detected = jnp.any(distance <= params.ray_range, axis=-1)
    nearest = jnp.argmin(distance, axis=-1).astype(jnp.int32)
    return distance, detected, nearest


def ground(position: jnp.ndarray, pattern: jnp.ndarray, params: ModelParams) -> jnp.ndarray:
    """Ground sensor g: colour of the tile under each robot centre (int32, 1 White, 0 Black)."""
    g = pattern.shape[0]
    tile = params.arena_size / g
    idx = jnp.clip(jnp.floor(position / tile).astype(jnp.int32), 0, g - 1)
    return pattern.reshape(-1)[idx[:, 0] * g + idx[:, 1]].astype(jnp.int32)


def pairwise_sq_distance(position: jnp.ndarray) -> jnp.ndarray:
    """(N, N) squared centre distances."""
    rel = position[None, :, :] - position[:, None, :]
    return jnp.sum(rel**2, axis=-1)
