"""Per-step random numbers of a swarm: counter-based, from the run's key and the step index.

Each robot's numbers at step t are the Threefry-2x32 hash (the generator behind
jax.random) of the counter (t, robot) under the run's key, so they depend only on
the run's key, the step and the robot, never on the batch the run is in. Hashing
the counters of all robots and swarms in one elementwise call keeps the work in the
kernel's batch-minor layout: replacing a key split and a `uniform` call per swarm and
step by it raised the step rate by 22 % (12.0 -> 14.7 M robot-steps/s on one core).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from cdmjax.swarm import backend
from cdmjax.swarm.numerics import key_words, to_uniform

_MECH_STREAM = 0x80000000  # counter bit that separates the mechanisms' keys from the uniforms


def threefry2x32(k1, k2, x1, x2):
    """Threefry-2x32 (20 rounds, Salmon et al. 2011), elementwise over broadcastable
    uint32 arrays: the hash of jax.random's default generator, in the active backend's
    form (`backend.threefry`)."""
    return backend.threefry(k1, k2, x1, x2)


def _hash(key: jax.Array, t, stream: int, n: int):
    k1, k2 = key_words(key)
    return _hash_robots(k1[None], k2[None], t, jnp.arange(n).reshape((n,) + (1,) * k1.ndim), stream)


def _hash_robots(k1, k2, t, robot, stream: int):
    """The hash of the counters (t, robot | stream) under the key words (k1, k2), broadcast together."""
    robot = jnp.asarray(robot).astype(jnp.uint32) | jnp.uint32(stream)
    shape = jnp.broadcast_shapes(k1.shape, robot.shape)
    step = jnp.asarray(t).astype(jnp.uint32)
    return threefry2x32(*(jnp.broadcast_to(x, shape) for x in (k1, k2, step, robot)))


@backend.shared(pair=True)
def step_uniforms(key: jax.Array, t, n: int):
    """(u_motion, u_decision), each (N, *batch) uniforms, of step `t` of runs with `key` (*batch)."""
    b1, b2 = _hash(key, t, 0, n)
    return to_uniform(b1), to_uniform(b2)


def step_mechanism_keys(key: jax.Array, t, n: int) -> jnp.ndarray:
    """(N, *batch, 2) raw PRNG keys of the robots' decisions at step `t` (independent of the uniforms)."""
    return jnp.stack(step_mechanism_words(key, t, n), axis=-1)


def step_mechanism_words(key: jax.Array, t, n: int) -> jnp.ndarray:
    """The same keys as (2, N, *batch), each key word contiguous over the batch (the
    kernel's layout: stacked last, XLA interleaved the two words in memory every step)."""
    return jnp.stack(_hash(key, t, _MECH_STREAM, n), axis=0)


def mechanism_words_at(key: jax.Array, t, robot: jnp.ndarray, swarm: jnp.ndarray) -> jnp.ndarray:
    """`step_mechanism_words(key, t, n)[:, robot, swarm]` for runs with `key` (B,) and
    index arrays `robot`, `swarm` of one shape S: (2, *S), only those robots hashed."""
    k1, k2 = key_words(key)
    return jnp.stack(_hash_robots(k1[swarm], k2[swarm], t, robot, _MECH_STREAM), axis=0)


def exponential(u: jnp.ndarray, mean) -> jnp.ndarray:
    """Exp(mean) sample from a uniform u in [0, 1)."""
    return -mean * backend.log1p(-u)
