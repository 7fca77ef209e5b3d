"""State invariants of the kernel, checked at every step of long rollouts (the soak check).

`violations(state, config, params)` evaluates each invariant on a batch of states;
`soak` runs a batch through the unchanged `simulator.step` and records, per invariant,
the first (step, run) at which it failed.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax.swarm import sensors, simulator
from cdmjax.config import ModelParams, SimConfig
from cdmjax.swarm.layout import off_diagonal

# Rigid bodies (contact model): deepest overlap measured by `python -m experiments.soak`
# (argos preset, every mechanism, 6.7 M robot-steps each): 1.4e-7 m, float rounding of
# the contact solver. The check allows 1e-5 m. (The paper presets let bodies overlap by
# design; there the soak measured up to 1.2 cm and checks nothing.)
CONTACT_OVERLAP_TOLERANCE = 1e-5
# With the ARGoS avoidance (vector_avoidance) robots pivot forward into each other and
# against walls while they turn away; the contact solver's passes then leave overlaps.
# Measured by `python -m experiments.soak --presets argos-code --robot-steps 6e6 --runs 32`
# (4 passes, every mechanism, 1 M robot-steps each): 4.2 mm at the deepest (one pass:
# 1.7 cm). The check allows 1 cm there (docs/model.md).
PIVOT_OVERLAP_TOLERANCE = 1e-2


def overlap_tolerance(config: SimConfig) -> float:
    """The deepest body overlap (m) the contact model may leave under `config`."""
    return PIVOT_OVERLAP_TOLERANCE if config.vector_avoidance else CONTACT_OVERLAP_TOLERANCE
POSITION_TOLERANCE = 1e-5

INVARIANTS = ("finite", "inside_arena", "bodies_apart", "queue_count", "queue_slots", "unique_senders", "opinion",
              "quality_range")


def violations(state: simulator.SwarmState, config: SimConfig, params: ModelParams) -> dict[str, jnp.ndarray]:
    """Per invariant, a (*batch) bool: the invariant is violated in that run now.

    finite: every float field finite; inside_arena: every centre at least a radius from
    the walls; bodies_apart (contact model only): no two bodies overlap by more than
    overlap_tolerance(config); queue_count: insertions since the last clear >= 0;
    queue_slots: the filled slots are exactly the first min(count, Q); unique_senders:
    no sender twice in a queue, never the robot itself; opinion: in {0, 1};
    quality_range: every quality estimate, own or received, in [0, 1].
    """
    n, q = config.n_robots, config.queue_size
    floats = [x for x in jax.tree_util.tree_leaves(state.replace(key=None)) if jnp.issubdtype(x.dtype, jnp.floating)]
    bad_finite = jnp.zeros(state.opinion.shape[1:], bool)
    for x in floats:
        bad_finite = bad_finite | jnp.any(~jnp.isfinite(x), axis=tuple(range(x.ndim - bad_finite.ndim)))
    r, size = params.robot_radius, params.arena_size
    pos = state.body.position  # (N, 2, *b)
    outside = jnp.any((pos < r - POSITION_TOLERANCE) | (pos > size - r + POSITION_TOLERANCE), axis=(0, 1))
    if config.body_model == "contact":
        bodies = jnp.any(_overlaps(pos, r) > overlap_tolerance(config), axis=(0, 1))
    else:
        bodies = jnp.zeros_like(outside)
    count, ids = state.queue.count, state.queue.ids  # (N, *b), (N, Q, *b)
    size_q = jnp.minimum(count, q)
    slot = jnp.arange(q).reshape((1, q) + (1,) * (ids.ndim - 2))
    filled = ids >= 0
    slots_bad = jnp.any(filled != (slot < size_q[:, None]), axis=(0, 1))
    same = (ids[:, :, None] == ids[:, None, :]) & filled[:, :, None] & filled[:, None, :]
    diag = jnp.eye(q, dtype=bool).reshape((1, q, q) + (1,) * (ids.ndim - 2))
    self_id = ids == jnp.arange(n).reshape((n, 1) + (1,) * (ids.ndim - 2))
    senders_bad = jnp.any(same & ~diag, axis=(0, 1, 2)) | jnp.any(self_id & filled, axis=(0, 1))
    return dict(finite=bad_finite, inside_arena=outside, bodies_apart=bodies,
                queue_count=jnp.any(count < 0, axis=0), queue_slots=slots_bad, unique_senders=senders_bad,
                opinion=jnp.any((state.opinion != 0) & (state.opinion != 1), axis=0),
                quality_range=jnp.any((state.phase.quality < 0) | (state.phase.quality > 1), axis=0)
                | jnp.any((state.queue.quals < 0) | (state.queue.quals > 1), axis=(0, 1)))


def _overlaps(pos: jnp.ndarray, radius) -> jnp.ndarray:
    """(N, N, *batch) overlap depth 2r - d of every pair of different bodies (0 on the diagonal)."""
    d = jnp.sqrt(sensors.pairwise_sq_distance(pos))
    return jnp.where(off_diagonal(pos.shape[0], pos.ndim - 2), 2 * radius - d, 0.0)


def max_overlap(state: simulator.SwarmState, params: ModelParams) -> jnp.ndarray:
    """Deepest overlap of two bodies (m, 0 if none) over the batch."""
    return jnp.maximum(jnp.max(_overlaps(state.body.position, params.robot_radius)), 0.0)


@partial(jax.jit, static_argnums=(0, 1, 2))
def _soak(mechanism, config, n_steps, settings, keys, mech_params, params):
    states, _, settings = simulator.start(keys, settings, config, params)
    first = {k: jnp.full(keys.shape[:1], -1, jnp.int32) for k in INVARIANTS}

    def run(mechanism, mech_params):
        def body(carry, t):
            state, first, deepest = carry
            state = simulator.step(state, t, settings, mech_params, mechanism, config, params)
            bad = violations(state, config, params)
            first = {k: jnp.where((first[k] < 0) & bad[k], t, first[k]) for k in INVARIANTS}
            if config.body_model == "contact":  # overlapping bodies are the model otherwise
                deepest = jnp.maximum(deepest, max_overlap(state, params))
            return (state, first, deepest), None

        (_, found, deepest), _ = jax.lax.scan(body, (states, first, jnp.float32(0.0)), jnp.arange(n_steps))
        return found, deepest

    return simulator.with_form(mechanism, mech_params, config.queue_size, run)


def soak(mechanism, settings, keys, config: SimConfig, params: ModelParams, n_steps: int, mech_params=None) -> dict:
    """Run a batch for n_steps, checking every invariant at every step.

    Returns {"violations": [(invariant, run, step), ...] (first failure per invariant and
    run), "max_overlap": deepest body overlap seen (m)}."""
    first, deepest = _soak(mechanism, config, int(n_steps), settings, keys, mech_params, params)
    out = []
    for k in INVARIANTS:
        steps = np.asarray(first[k])
        for run in np.nonzero(steps >= 0)[0]:
            out.append((k, int(run), int(steps[run])))
    return dict(violations=out, max_overlap=float(deepest))
