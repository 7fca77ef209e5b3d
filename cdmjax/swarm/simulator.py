"""The swarm simulator: state, `reset`, the pure `step`, and batched rollouts.

`step` advances one swarm, or a batch of independent swarms at once: every array
of a SwarmState has the robot axis first and the batch axis (if any) last, the
layout in which XLA vectorises the step over swarms (see cdmjax/swarm/layout.py). The
decision mechanism, a function of one robot, is vmapped over robots and swarms.
`simulate` takes a flat leading batch axis (settings x genomes x runs, flattened by
the caller), moves it last, and advances time with `lax.scan`, accumulating the
metrics in the carry. The step index is shared by the whole batch, so the periodic
events (proximity polls, broadcast rounds) are real `lax.cond` branches, skipped on the
steps where they do not happen.

The step is written as the model: its few operations whose fast form differs between
backends are named calls of `cdmjax/swarm/backend.py` (the plain form, what a GPU runs,
or the CPU's in cdmjax/swarm/cpu.py, bit for bit the same). The step traces its body
inside `backend.use(policy, t)`, the policy the `Execution` resolved; no function of
the model takes the backend as an argument. Who is near whom (the rays' targets, the
pairs in contact, who hears whom) is one query each of the spatial layer
(cdmjax/swarm/spatial.py), all pairs or cell lists, the `Execution`'s choice too; a run
whose cell lists overflowed runs again with larger ones (`with_larger_capacities`).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct
from jax.sharding import PartitionSpec

from cdmjax.swarm import backend, devices, messaging, motion, numerics, phases, rng, sensors
from cdmjax.swarm.arena import Setting
from cdmjax.swarm.spatial import ALL_PAIRS, Spatial
from cdmjax.config import ModelParams, SimConfig, validate_duration
from cdmjax.mechanisms import Mechanism, make_inputs
from cdmjax.mechanisms.base import unsure_of


@struct.dataclass
class SwarmState:
    """State of one swarm, or of a batch of B swarms.

    Arrays have the robot axis first and, for a batch, the swarm axis last: (N, *batch),
    position (N, 2, *batch), queues (N, Q, *batch); `key` holds one PRNG key per swarm
    (batch axis first, as jax.random keeps it).

    Attributes:
        body: poses (motion.Body).
        walk: random-walk state and the last proximity reading (motion.Walk).
        opinion: 1 White, 0 Black.
        phase: exploration / dissemination (phases.Phase).
        queue: message queues (messaging.Queue).
        key: the run's PRNG key (fixed; each step's numbers are hashed from it and the
            step index, cdmjax/swarm/rng.py).
        near: the rays' and the contacts' neighbour lists (neighbours.Near) where the
            spatial layer keeps them (cdmjax/swarm/spatial.py), else None.
        overflows: (*batch) int32, the queries of the spatial layer at which the swarm's
            lists or cells may have missed a robot: polls, broadcast rounds, and steps
            whose contact passes found the lists stale (with lists; else None).
        memory: the mechanism's per-robot memory (Mechanism.memory; `initial_memory`),
            each leaf (N, *leaf, *batch); None for a mechanism without one.
    """

    body: motion.Body
    walk: motion.Walk
    opinion: jnp.ndarray
    phase: phases.Phase
    queue: messaging.Queue
    key: jax.Array
    near: Any = None
    overflows: Any = None
    memory: Any = None


@struct.dataclass
class Tracker:
    """Metrics accumulated during a rollout (steps are 1-based: step k ends at k*dt).

    Attributes:
        consensus_step: first step at which all robots agree (-1: never), T_N.
        consensus_opinion: the opinion of that first consensus (-1: none).
        correct_step: first step at which all robots hold the dominant colour (-1: never).
        late_sum: sum of the fraction of robots holding the dominant colour over the
            steps of the late window (simulate's `late_window`; 0 without one).
    """

    consensus_step: jnp.ndarray
    consensus_opinion: jnp.ndarray
    correct_step: jnp.ndarray
    late_sum: jnp.ndarray


@struct.dataclass
class Trace:
    """Per-step record of a rollout (only when asked for; memory grows with time)."""

    position: jnp.ndarray  # (T, N, 2)
    heading: jnp.ndarray  # (T, N)
    opinion: jnp.ndarray  # (T, N)
    decided: jnp.ndarray  # (T, N) bool: robot applied its mechanism at this step
    inputs: jnp.ndarray  # (T, N, 4) the (w, l, g, o) it decided on (valid where decided)


@struct.dataclass
class RunResult:
    """Outcome of each run of a batch (leading batch axis).

    Attributes:
        consensus_time: T_N in seconds, NaN when no consensus was reached.
        consensus_opinion: opinion of the first consensus (-1: none).
        consensus_correct: the first consensus was on the dominant colour.
        correct_time: first time all robots held the dominant colour (NaN: never).
        exit: the correct consensus was reached at some time (counts for E_N, also
            after a first, wrong consensus).
        final_correct_fraction: fraction of robots holding the dominant colour at the
            last simulated step (the fitness F of one evaluation).
        late_correct_fraction: that fraction averaged over the steps of the late window
            (simulate's `late_window`); without one, equal to final_correct_fraction.
        steps: steps simulated (smaller than the duration when stopped early: then the
            steps of the runs simulated together with it, its device's share or block;
            with Execution.compact, the run's own).
        neighbour_overflows: the queries of the spatial layer at which the run's
            neighbour lists or cells may have missed a robot at the capacities it was
            first run with (cdmjax/swarm/spatial.py); such a run was run again with
            larger ones, so that its outcome is all pairs'. Always 0 without lists.
    """

    consensus_time: jnp.ndarray
    consensus_opinion: jnp.ndarray
    consensus_correct: jnp.ndarray
    correct_time: jnp.ndarray
    exit: jnp.ndarray
    final_correct_fraction: jnp.ndarray
    late_correct_fraction: jnp.ndarray
    steps: jnp.ndarray
    neighbour_overflows: jnp.ndarray


def reset(key: jax.Array, setting: Setting, config: SimConfig, params: ModelParams,
          spatial: Spatial | None = None) -> SwarmState:
    """Initial state of one swarm: straight motion, exploring, empty queues (and the
    neighbour lists of the spatial layer `spatial`, default Spatial(), if it keeps any)."""
    search = _search(spatial, config)
    n, q = config.n_robots, config.queue_size
    k_run, k_str, k_exp = jax.random.split(key, 3)
    zeros = jnp.zeros((n,), jnp.float32)
    heading = setting.heading.astype(jnp.float32)
    sin_h, cos_h = numerics.sincos(heading)
    return SwarmState(
        body=motion.Body(setting.position.astype(jnp.float32), heading, sin_h, cos_h),
        walk=motion.Walk(
            mode=jnp.zeros((n,), jnp.int32),
            straight_left=rng.exponential(jax.random.uniform(k_str, (n,)), params.straight_mean),
            rotate_left=zeros,
            turn_dir=jnp.ones((n,), jnp.float32),
            target=zeros,
            zeta=jnp.full((n,), params.zeta_max, jnp.float32),
            detected=jnp.zeros((n,), bool),
            nearest=jnp.zeros((n,), jnp.int32)),
        opinion=setting.opinion.astype(jnp.int32),
        phase=phases.start(jax.random.uniform(k_exp, (n,)), params),
        queue=messaging.empty(n, q),
        key=k_run,
        near=search.initial_lists(setting.position.astype(jnp.float32), params),
        overflows=jnp.int32(0) if search.listed else None,
    )


def _search(spatial: Spatial | None, config: SimConfig):
    """The spatial layer's interface for a swarm of config.n_robots (`spatial`, default Spatial())."""
    return (spatial or Spatial()).search(config.n_robots)


def step(state: SwarmState, t, setting: Setting, mech_params: Any, mechanism: Mechanism,
         config: SimConfig, params: ModelParams, with_inputs: bool = False, policy: str = backend.AUTO,
         spatial: Spatial | None = None):
    """Advance a swarm (or a batch of swarms, batch axis last) by one step of config.dt.

    `t` is the 0-based step index; the step's random numbers are hashed from the run's
    key and `t` (cdmjax/swarm/rng.py). `setting` has the state's layout (pattern
    (G, G, *batch)); `mech_params` has a leading batch axis and is what the mechanism's
    `fn` takes (`Mechanism.prepared` of the runs' params). `policy`: the backend's forms
    (cdmjax/swarm/backend.py; the same state whichever); `spatial`: the neighbour search
    the state was `reset` with (default Spatial()). Returns the new state (and, when
    `with_inputs`, the (decided, inputs) of this step). Batches itself: refuses
    `jax.vmap` (`unbatched`).
    """
    state, t, setting, mech_params = unbatched((state, t, setting, mech_params))
    search = _search(spatial, config)
    return _step_at(state, t, setting, mech_params, mechanism, config, params, search, with_inputs, policy)


def _step_at(state: SwarmState, t, setting: Setting, mech_params: Any, mechanism: Mechanism,
             config: SimConfig, params: ModelParams, search, with_inputs: bool = False, policy: str = backend.AUTO):
    """`step` with its spatial layer's interface `search` (without the vmap guard: what the rollouts call)."""
    n = config.n_robots
    with backend.use(policy, t):
        u_motion, u_decision = rng.step_uniforms(state.key, t, n)
        words = _Words(lambda: rng.step_mechanism_words(state.key, t, n),
                       lambda robot, swarm: rng.mechanism_words_at(state.key, t, robot, swarm))
        return _step(state, t, setting, mech_params, mechanism, config, params, search, u_motion, u_decision,
                     words, with_inputs)


@jax.custom_batching.custom_vmap
def unbatched(tree):
    """`tree` itself; under `jax.vmap`, a ValueError. `step` and `simulate` batch their
    runs themselves: vmapped, every conditional of the step (the proximity poll, the
    broadcast round, the fallbacks) would become both of its branches at every step,
    silently, and the early stop would wait for a predicate over the vmapped axis."""
    return tree


@unbatched.def_vmap
def _refuse_vmap(axis_size, in_batched, tree):
    raise ValueError("simulate and step take a batch of runs themselves (simulate: a leading batch axis of settings, "
                     "keys and params; step: the swarm axis last), so they refuse jax.vmap, under which every "
                     "conditional of the step would run both branches: pass the batch to them instead")


def step_with_noise(state: SwarmState, t, setting: Setting, mech_params: Any, mechanism: Mechanism,
                    config: SimConfig, params: ModelParams, u_motion, u_decision, mech_keys,
                    with_inputs: bool = False, policy: str = backend.AUTO, spatial: Spatial | None = None):
    """`step` with its random numbers given: (N, *batch) uniforms for motion and decision
    events, and (N, *batch, 2) raw PRNG keys of the robots' decisions."""
    search = _search(spatial, config)
    words = _Words(lambda: jnp.moveaxis(mech_keys, -1, 0),
                   lambda robot, swarm: jnp.moveaxis(mech_keys[robot, swarm], -1, 0))
    with backend.use(policy, t):
        return _step(state, t, setting, mech_params, mechanism, config, params, search, u_motion, u_decision,
                     words, with_inputs)


class _Words(NamedTuple):
    """The robots' decision keys of a step as uint32 words: `every()` (2, N, *batch), or
    `at(robot, swarm)` (2, K) for index arrays (K,) of a single batch axis; the kernel
    hashes only what it asks for."""

    every: Callable[[], jnp.ndarray]
    at: Callable[[jnp.ndarray, jnp.ndarray], jnp.ndarray]


def _step(state: SwarmState, t, setting: Setting, mech_params: Any, mechanism: Mechanism, config: SimConfig,
          params: ModelParams, search, u_motion, u_decision, words: _Words, with_inputs: bool = False):
    """One step of the model, in its order: sense, walk, move, ground, phase, broadcast,
    decide, restart (`step_with_noise` with the decisions' keys as `_Words`; `search`,
    the spatial layer's interface)."""
    if mechanism.memory is not None and state.memory is None:
        raise ValueError(f"mechanism {mechanism.name!r} keeps a memory: give the state one "
                         "(state.replace(memory=simulator.initial_memory(mechanism, mech_params, n_robots, batch)))")
    walk, near, overflows = _sense(state, t, config, params, search)
    walk = motion.transition(walk, u_motion, state.body.heading, params, config)
    walk, body, stale = motion.act(walk, state.body, params, config, near, search)
    if stale is not None:
        overflows = overflows + stale
    g = sensors.ground(body.position, setting.pattern, params)
    phase, roles = phases.advance(state.phase, state.opinion, g, _due(t, config, config.ground_period), params,
                                  config)
    queue, overflows = _broadcast(state, t, body, roles, mechanism, config, params, search, overflows)
    if mechanism.memory is None:
        decided, memory = _decisions(mechanism, roles.deciding, words, queue, g, state.opinion, state.phase.quality,
                                     mech_params, config.queue_size, config.decision_window), None
    else:
        memory = _on_schedule(t, config, config.ground_period,
                              lambda m: _observe(mechanism.memory, m, g, roles.sampling, mech_params), state.memory)
        decided, memory = _decide_with_memory(mechanism, roles.deciding, words.every(), _view(queue, config), g,
                                              state.opinion, state.phase.quality, mech_params, config.queue_size,
                                              memory)
    new_state = state.replace(body=body, walk=walk, near=near, overflows=overflows, opinion=jnp.where(roles.deciding, decided, state.opinion),
                              phase=phases.restart(phase, roles, u_decision, params, mechanism.modulated),
                              queue=messaging.clear(queue, roles.deciding), memory=memory)
    if with_inputs:
        inputs = _inputs(_view(queue, config), g, state.opinion, state.phase.quality, config.queue_size)
        return new_state, (roles.deciding, inputs.features())
    return new_state


def _view(queue: messaging.Queue, config: SimConfig):
    """The queue as the decisions read it (`messaging.view` of its decision_window newest entries)."""
    return messaging.view(queue, config.decision_window or None)


def _due(t, config: SimConfig, period: float):
    """Whether an event of `period` seconds happens at step `t` (every whole number of periods)."""
    return t % config.every(period) == 0


def _on_schedule(t, config: SimConfig, period: float, event, state):
    """`event(state)` at the steps where an event of `period` seconds happens, else `state`.

    The step index is shared by a whole batch, so this is one conditional for the batch:
    the event's work is skipped at the steps between (a proximity poll every 3 steps of
    the paper's model, a broadcast round every 20)."""
    return jax.lax.cond(_due(t, config, period), event, lambda s: s, state)


def _sense(state: SwarmState, t, config: SimConfig, params: ModelParams, search):
    """The proximity sensors, polled every proximity_period (the reading held in between):
    the walk with the new reading, the rays' neighbour lists (the spatial layer's query,
    None without lists) and the overflow counts, with this poll's."""
    def poll(walk_near):
        walk, near, overflows = walk_near
        body = state.body
        near = search.rays_lists(near, body.position, params)
        distance, detected, nearest = sensors.proximity(body.position, body.heading, params,
                                                        (body.sin_heading, body.cos_heading), near)
        if config.vector_avoidance:  # the reading is the pivot decision and its direction
            detected, nearest = sensors.vector_reading(distance, params)
        if near is not None:
            overflows = overflows + near.overflow
        return walk.replace(detected=detected, nearest=nearest), near, overflows

    return _on_schedule(t, config, config.proximity_period, poll, (state.walk, state.near, state.overflows))


def _broadcast(state: SwarmState, t, body: motion.Body, roles: phases.Roles, mechanism: Mechanism,
               config: SimConfig, params: ModelParams, search, overflows):
    """The queues after this step's broadcast round (every broadcast_period, after the
    move): each sender's opinion (and, for a mechanism that uses them, its quality) to
    every listener within comm_range, found by the spatial layer's query; and the
    overflow counts, with this round's."""
    quality = state.phase.quality if mechanism.uses_quality else None

    def round_(queue_overflows):
        queue, overflows = queue_overflows
        heard, overflow = search.hearing(body.position, params, roles.sender, roles.listener)
        queue = messaging.receive(queue, state.opinion, heard, refresh=config.refresh_known_sender, quality=quality)
        return queue, (overflows if overflow is None else overflows + overflow)

    return _on_schedule(t, config, config.broadcast_period, round_, (state.queue, overflows))


def _decisions(mechanism: Mechanism, deciding, words: _Words, queue: messaging.Queue, g, o, own_quality,
               mech_params, queue_max: int, window: int = 0):
    """(N, *batch) int32 holding every deciding robot's new opinion (the other robots'
    entries are not decisions: the caller keeps their opinions): the mechanism of each
    robot on its queue (its `window` newest entries; 0: all), sensors and key (the CPU's
    form runs it on the deciding robots alone, `backend.decisions`)."""
    keep = window or None
    def dense():
        decided, _ = _decide(mechanism, words.every(), messaging.view(queue, keep), g, o, own_quality, mech_params,
                             queue_max, o.ndim - 1)
        return decided.astype(jnp.int32)

    def decide_at(robot, swarm):  # the decisions of robots (robot[k], swarm[k]) of a single batch axis
        picked = messaging.Queue(queue.ids[robot, :, swarm], queue.ops[robot, :, swarm],
                                 queue.quals[robot, :, swarm], queue.count[robot, swarm])
        ops, quals, size = messaging.view(picked, keep)
        inputs = make_inputs(ops, size, g[robot, swarm], o[robot, swarm], queue_max, quality=quals,
                             own_quality=own_quality[robot, swarm])
        mp = None if mech_params is None else jax.tree_util.tree_map(lambda x: x[swarm], mech_params)
        decided = jax.vmap(mechanism.fn, in_axes=(1, 0, None if mp is None else 0))(words.at(robot, swarm), inputs, mp)
        return decided.astype(jnp.int32)

    return backend.decisions(dense, deciding, decide_at, o)


def _decide(mechanism: Mechanism, keys, queue_view, g, o, own_quality, mech_params, queue_max: int, batch_ndim: int):
    """The mechanism of one robot, vmapped over robots and swarms.

    keys (2, N, *batch), the words of each robot's key (stacked last, XLA interleaved
    the two words in memory every step and evaluated a rule that draws, VM or DC, one
    lane at a time); queue_view = (opinions, qualities, |Q|) as messaging.view gives
    them ((N, Q, *batch) twice, (N, *batch)); g, o, own_quality (N, *batch). Returns the
    decisions (N, *batch) and the batched DecisionInputs they were made on.
    """
    inputs = _inputs(queue_view, g, o, own_quality, queue_max)
    decided = _robotwise(lambda p, key, x: mechanism.fn(key, x, p), mech_params, batch_ndim, keys, inputs,
                         robot_axes=_KEY_INPUT_AXES[0], swarm_axes=_KEY_INPUT_AXES[1], out_axes=1)
    return decided, inputs


def _robotwise(fn, mech_params, batch_ndim: int, *arrays, robot_axes=None, swarm_axes=None, out_axes=-1):
    """`fn(one run's params, *one robot's arrays)` over robots (each array's
    `robot_axes`, default axis 0) and swarms (`swarm_axes`, default each array's last
    axis; `mech_params` their leading axis), the outputs' swarm axis at `out_axes`."""
    robot_axes = (0,) * len(arrays) if robot_axes is None else tuple(robot_axes)
    per_robot = jax.vmap(fn, in_axes=(None,) + robot_axes)
    if batch_ndim == 0:
        return per_robot(mech_params, *arrays)
    swarm_axes = (-1,) * len(arrays) if swarm_axes is None else tuple(swarm_axes)
    return jax.vmap(per_robot, in_axes=(None if mech_params is None else 0,) + swarm_axes,
                    out_axes=out_axes)(mech_params, *arrays)


# the robot and swarm axes of the decision keys (2, N, *batch) and of the inputs as _inputs
# builds them (N, *batch, ...)
_KEY_INPUT_AXES = ((1, 0), (2, 1))


def _select(mask, new, old):
    """`new` where `mask` (one robot's bool), else `old`, leaf by leaf."""
    return jax.tree_util.tree_map(lambda a, b: jnp.where(mask, a, b), new, old)


def _observe(memory_spec, memory, g, sampling, mech_params):
    """Every robot's memory after this step's ground samples (`Memory.observe` where the
    robot samples; unchanged without an observe)."""
    if memory_spec.observe is None:
        return memory
    return _robotwise(lambda p, m, g, s: _select(s, memory_spec.observe(m, g, p), m), mech_params, g.ndim - 1,
                      memory, g, sampling)


def _decide_with_memory(mechanism: Mechanism, deciding, keys, queue_view, g, o, own_quality, mech_params,
                        queue_max: int, memory):
    """The decisions (N, *batch) and memories of a mechanism with a memory: `fn` on every
    robot, its memory kept where the robot does not decide (the plain form on every
    backend: the CPU's few-robot gather serves mechanisms without memory)."""
    inputs = _inputs(queue_view, g, o, own_quality, queue_max)

    def one(p, key, x, m, d):
        opinion, new = mechanism.fn(key, x, p, m)
        return jnp.asarray(opinion, jnp.int32), _select(d, new, m)

    robot_axes, swarm_axes = _KEY_INPUT_AXES
    return _robotwise(one, mech_params, o.ndim - 1, keys, inputs, memory, deciding, robot_axes=robot_axes + (0, 0),
                      swarm_axes=swarm_axes + (-1, -1), out_axes=(1, -1))


def initial_memory(mechanism: Mechanism, mech_params, n_robots: int, batch: int | None):
    """Every robot's memory at the start of a batch of `batch` runs (Memory.init of each
    run's params, leading axis B, or None), in the kernel's layout (N, *leaf, B); one
    swarm's (N, *leaf) when `batch` is None; None without a memory."""
    if mechanism.memory is None:
        return None
    init = mechanism.memory.init
    if batch is None:
        one = jax.tree_util.tree_map(jnp.asarray, init(mech_params))
        return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n_robots,) + x.shape), one)
    if mech_params is None:
        runs = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(jnp.asarray(x), (batch,) + jnp.shape(x)), init(None))
    else:
        runs = jax.vmap(init)(mech_params)
    return jax.tree_util.tree_map(
        lambda x: jnp.broadcast_to(jnp.moveaxis(x, 0, -1)[None], (n_robots,) + x.shape[1:] + (batch,)), runs)


def _inputs(queue_view, g, o, own_quality, queue_max: int):
    """Every robot's DecisionInputs (batched, the queue axis moved last) from
    messaging.view's (opinions, qualities, |Q|) and its own sensors."""
    ops, quals, size = queue_view
    return make_inputs(jnp.moveaxis(ops, 1, -1), size, g, o, queue_max, quality=jnp.moveaxis(quals, 1, -1),
                       own_quality=own_quality)


def init_tracker(batch_shape: tuple = ()) -> Tracker:
    """Tracker of a swarm (or a batch of swarms) before the first step."""
    none = jnp.full(batch_shape, -1, jnp.int32)
    return Tracker(none, none, none, jnp.zeros(batch_shape, jnp.float32))


def track(tracker: Tracker, opinion: jnp.ndarray, dominant, step_no, late_after: int | None = None) -> Tracker:
    """Record first consensus and first correct consensus after step `step_no` (1-based),
    and, when `late_after` (a step number, traced or not) is given, add the fraction
    correct of every step after it to `late_sum`.

    opinion (N, *batch); dominant and the tracker's fields (*batch)."""
    agree = jnp.all(opinion == opinion[0], axis=0)
    first = agree & (tracker.consensus_step < 0)
    correct = agree & (opinion[0] == dominant) & (tracker.correct_step < 0)
    late_sum = tracker.late_sum
    if late_after is not None:
        late_sum = late_sum + jnp.where(step_no > late_after, jnp.mean(opinion == dominant, axis=0), 0.0)
    return Tracker(
        consensus_step=jnp.where(first, step_no, tracker.consensus_step).astype(jnp.int32),
        consensus_opinion=jnp.where(first, opinion[0], tracker.consensus_opinion).astype(jnp.int32),
        correct_step=jnp.where(correct, step_no, tracker.correct_step).astype(jnp.int32),
        late_sum=late_sum.astype(jnp.float32),
    )


def absorbed(state: SwarmState) -> jnp.ndarray:
    """Runs (*batch) in an absorbed consensus: all robots and every filled queue entry agree.

    Reaching a consensus is not enough: a queue can still hold an opposite opinion heard
    before its sender switched (refreshed, if at all, only when that sender broadcasts
    again), and VM, MR or HC2 can then leave the consensus. In an absorbed state every message already held
    and every message still to come (senders broadcast their current opinion) carries
    the consensus opinion, so a mechanism that keeps o when all its inputs agree with o
    (Mechanism.absorbing) can never leave it.
    """
    filled = messaging.filled(state.queue)
    agree = jnp.all(state.opinion == state.opinion[0], axis=0)
    queues_agree = jnp.all(~filled | (state.queue.ops == state.opinion[0][None, None]), axis=(0, 1))
    return agree & queues_agree


def _finished(tracker: Tracker, state: SwarmState, absorbing: bool) -> jnp.ndarray:
    """Both metrics of a run are final: the correct consensus was reached (so was a first
    one), or, for an absorbing mechanism, the run sits in an absorbed (wrong) consensus."""
    done = tracker.correct_step >= 0
    if absorbing:  # an absorbed state is a consensus, so the first one is recorded
        done = done | absorbed(state)
    return done


def simulate(
    mechanism: Mechanism,
    settings: Setting,
    keys: jax.Array,
    config: SimConfig,
    params: ModelParams,
    duration: float,
    mech_params: Any = None,
    early_stop: bool = False,
    chunk_steps: int = 200,
    execution: devices.Execution | None = None,
    run_params: dict | None = None,
    late_window: float = 0.0,
) -> RunResult:
    """Simulate a batch of runs (leading axis B of `settings`, `keys` and `mech_params`).

    Traceable: fitness evaluation calls it inside its own jit. A mechanism with a
    fallback (`Mechanism.fallback`: a network's table, the direct network where the
    table is unsure) runs in one form per kernel where its params are known before
    launch: the batch by the prepared form, and its unsure runs again by the fallback
    (`by_form`); inside a jit, the form is chosen per block at run time (`with_form`).
    The outcomes are the same either way.

    Args:
        mechanism: the decision mechanism (all runs of the batch use it).
        settings: batched Setting (B, ...).
        keys: (B,) PRNG keys, one per run; a run's outcome depends only on its own
            setting, key and params, never on the batch it is in.
        mech_params: mechanism parameters with a leading axis B (None for rules).
        early_stop: stop once every run's T_N and E_N are final: each run has reached
            the correct consensus or, for an absorbing mechanism, an absorbed one
            (`absorbed`); the outcomes equal those without early stop (tested). See
            RunResult.steps; the final state is then not the state at `duration`. With
            `execution.compact`, by compaction (`_compacted`; not inside a jit).
        chunk_steps: steps between early-stop checks.
        execution: blocks and devices (default: devices.default_execution()); any
            batch size works, padded here to the devices and blocks (`batch_layout`).
        run_params: scalar ModelParams fields given per run, {name: (B,) array}, in place
            of `params`' values (e.g. a communication range per run, so that a sweep's
            grid points of one shape share a call). Each run is then the run it would
            be with those values in `params` (tested bit for bit).
        late_window: seconds at the end of the run over which RunResult's
            late_correct_fraction averages the fraction correct (0: none; not with
            early_stop, which may end a run before its window).
    """
    settings, keys, mech_params, run_params = unbatched((settings, keys, mech_params, run_params))
    n_steps = config.n_steps(validate_duration(duration))
    late_steps = late_window_steps(late_window, duration, config, early_stop)
    if settings.position.ndim != 3 or settings.position.shape[1] != config.n_robots:
        raise ValueError(
            f"settings must be batched (B, {config.n_robots}, 2); got {settings.position.shape}")
    run_params = check_run_params(run_params, params, keys.shape[0])
    unsure = _unsure_before_launch(mechanism, mech_params, config.queue_size)
    if unsure is not None:
        return by_form(mechanism, unsure, settings, keys, mech_params, run_params,
                       lambda form, s, k, mp, rp: simulate(form, s, k, config, params, duration, mp, early_stop,
                                                           chunk_steps, execution, rp, late_window))
    execution = (execution or devices.default_execution()).resolved()
    b = keys.shape[0]
    compacted = early_stop and execution.compact and not _traced((settings, keys, mech_params, run_params, params)) \
        and (mechanism.fallback is None or mech_params is None)
    if compacted:
        result = _compacted(mechanism, settings, keys, config, params, n_steps, mech_params, run_params,
                            int(chunk_steps), execution)
    else:
        padded, _ = batch_layout(b, execution)
        inputs = devices.pad_to((settings, keys, (mech_params, run_params)), b, padded)
        result = _simulate(mechanism, config, bool(early_stop), int(chunk_steps), execution, late_steps > 0, *inputs,
                           params, (jnp.int32(n_steps), jnp.int32(late_steps)))
        result = result if padded == b else jax.tree_util.tree_map(lambda x: x[:b], result)

    def again(spatial, idx):  # the runs idx (None: all) with another spatial layer
        s, k, mp, rp = (settings, keys, mech_params, run_params) if idx is None else _runs_at(
            (settings, keys, mech_params, run_params), idx)
        return simulate(mechanism, s, k, config, params, duration, mp, early_stop, chunk_steps,
                        dataclasses.replace(execution, spatial=spatial), rp, late_window)

    # a block's early stop waits for its slowest run, so one run's first attempt could move
    # the others' steps and final fractions: with early stop by blocks, all runs again
    return with_larger_capacities(result, execution.spatial, config.n_robots, again, early_stop and not compacted)


def with_larger_capacities(result: RunResult, spatial: Spatial, n_robots: int, again, whole: bool = False
                           ) -> RunResult:
    """`result` with the runs whose spatial layer overflowed (RunResult.neighbour_overflows)
    replaced by `again(spatial', idx)`, the results of runs idx (None: all; all of them
    where `whole`) with the setting spatial': `Spatial.larger` (which overflows in turn
    are run again by it), or, inside a trace (no host round trip), all pairs for the
    whole batch where any run overflowed. A run's outcome does not depend on the batch
    it is in (tested), so each is the outcome its own run without overflow, all pairs',
    gives; its neighbour_overflows stay those of the first attempt."""
    counts = result.neighbour_overflows
    redone = _rerun(result, counts, spatial, n_robots, again, whole)
    return result if redone is result else redone.replace(neighbour_overflows=counts)


def _rerun(out, counts, spatial: Spatial, n_robots: int, again, whole: bool):
    """`with_larger_capacities` of any pytree `out` of runs (leading batch axis, or
    `whole`), `counts` (B,) the runs' overflows: `out` itself where none overflowed."""
    if not spatial.grid(n_robots):
        return out
    if isinstance(counts, jax.core.Tracer):
        all_pairs = dataclasses.replace(spatial, method=ALL_PAIRS)
        return jax.lax.cond(jnp.any(counts > 0), lambda: again(all_pairs, None), lambda: out)
    idx = np.flatnonzero(np.asarray(counts) > 0)
    if idx.size == 0:
        return out
    if whole:
        return again(spatial.larger(n_robots), None)
    return _put_runs(out, idx, again(spatial.larger(n_robots), idx))


def _runs_at(tree, idx):
    """The runs `idx` of a pytree whose leaves have a leading batch axis."""
    return jax.tree_util.tree_map(lambda x: x[idx], tree)


def _put_runs(result, idx, redone):
    """`result` with its runs `idx` replaced by those of `redone`."""
    return jax.tree_util.tree_map(lambda r, a: r.at[idx].set(a), result, redone)


def _traced(tree) -> bool:
    """Whether any leaf of `tree` is a tracer (a call inside someone's jit)."""
    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def _unsure_before_launch(mechanism: Mechanism, mech_params, queue_max: int) -> np.ndarray | None:
    """(B,) bool, the runs whose prepared form is unsure, for a mechanism with a fallback
    whose params are known before launch; None otherwise (no fallback, no params, or
    params traced: inside a jit, where `with_form` chooses at run time; known params
    closed over inside a trace of one's own come out of the check traced)."""
    if mechanism.fallback is None or not jax.tree_util.tree_leaves(mech_params) or _traced(mech_params):
        return None
    unsure = unsure_of(mechanism, mech_params, queue_max)
    return None if isinstance(unsure, jax.core.Tracer) else np.asarray(unsure)


def by_form(mechanism: Mechanism, unsure: np.ndarray, settings, keys, mech_params, run_params, run):
    """`run(form, settings, keys, mech_params, run_params)` of a batch of runs (leading
    axis B of every argument) one form per call, `unsure` (B,) the runs whose prepared
    form is unsure: the whole batch by the prepared form alone
    (`Mechanism.without_fallback`), then the unsure runs again by the fallback, their
    results put in place (every run by the fallback where all are). A run's outcome does
    not depend on the batch it is in (tested), so that each run's result is the one its
    own form gives; with early stop, RunResult.steps is each call's."""
    if unsure.all():
        return run(mechanism.fallback, settings, keys, mech_params, run_params)
    result = run(mechanism.without_fallback(), settings, keys, mech_params, run_params)
    if not unsure.any():
        return result
    idx = np.flatnonzero(unsure)
    return _put_runs(result, idx, run(mechanism.fallback, *_runs_at((settings, keys, mech_params, run_params), idx)))


MIN_RUNS_PER_DEVICE = 8


def batch_layout(batch: int, execution: devices.Execution) -> tuple[int, int | None]:
    """(padded, n_blocks): the size `simulate` pads a batch of `batch` runs to (repeating
    its last run), and the blocks each device runs its share in (None: one rollout).

    The devices get equal shares, and a device's blocks equal sizes. A share of fewer
    than MIN_RUNS_PER_DEVICE runs is padded to that many (no further than one block), so
    that every small batch shares one compiled kernel: a step of a few runs costs about
    its fixed overhead whatever their number (57-62 us for 8 or 16 runs on one core here,
    116 us for 64). Each run's outcome does not depend on the batch it is in (tested).
    """
    n_dev, per_block = execution.devices, execution.block_size
    per_dev = -(-batch // n_dev)
    if per_block is None or per_dev <= per_block:
        return n_dev * max(per_dev, min(MIN_RUNS_PER_DEVICE, per_block or MIN_RUNS_PER_DEVICE)), None
    n_blocks = -(-per_dev // per_block)
    return n_dev * n_blocks * -(-per_dev // n_blocks), n_blocks


def late_window_steps(late_window: float, duration: float, config: SimConfig, early_stop: bool = False) -> int:
    """The late window in steps; ValueError if it is negative, longer than the run, or
    asked for together with early stop."""
    late_window = float(late_window)
    if not (0.0 <= late_window <= duration) or math.isnan(late_window):
        raise ValueError(f"late_window must lie in [0, duration = {duration:g}] s, got {late_window}")
    if late_window > 0 and early_stop:
        raise ValueError("late_window needs whole runs: it cannot be combined with early_stop")
    return config.n_steps(late_window) if late_window > 0 else 0


def check_run_params(run_params: dict | None, params: ModelParams, batch: int) -> dict | None:
    """`run_params` as float32 (B,) arrays; ValueError for a name that is not a scalar
    ModelParams field or an array of another length."""
    if not run_params:
        return None
    out = {}
    for name, v in run_params.items():
        if not hasattr(params, name) or jnp.ndim(getattr(params, name)) != 0:
            raise ValueError(f"run_params: {name!r} is not a scalar ModelParams field")
        v = jnp.asarray(v, jnp.float32)
        if v.shape != (batch,):
            raise ValueError(f"run_params[{name!r}] must have shape ({batch},), got {v.shape}")
        out[name] = v
    return out


def batch_last(tree):
    """Move the leading batch axis of every array to the end (the kernel's layout)."""
    return jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, 0, -1) if x.ndim > 1 else x, tree)


def start(keys, settings, config, params, run_params=None, spatial: Spatial | None = None):
    """Initial states and trackers of a batch, and its settings, in the kernel's layout
    (`run_params`: per-run ModelParams fields, leading axis, as `simulate` takes them;
    `spatial`: the neighbour search, default Spatial())."""
    if run_params:
        states = jax.vmap(lambda k, s, rp: reset(k, s, config, params.replace(**rp), spatial))(keys, settings,
                                                                                              run_params)
    else:
        states = jax.vmap(lambda k, s: reset(k, s, config, params, spatial))(keys, settings)
    return _states_last(states), init_tracker(keys.shape[:1]), batch_last(settings)


def with_form(mechanism: Mechanism, mech_params, queue_max: int, run):
    """`run(mechanism', params')` for a batch of runs: the mechanism on its prepared
    params (`Mechanism.prepared`, once per run, not per step), or, where it has a
    fallback and some run of the batch is unsure (`Mechanism.unsure`), the fallback on
    the unprepared params, chosen for the whole batch by one `lax.cond`."""
    prepared = mechanism.prepared(mech_params, queue_max)
    if mechanism.fallback is None or mech_params is None:
        return run(mechanism, prepared)
    fallback = mechanism.fallback
    return jax.lax.cond(jnp.any(mechanism.unsure_runs(prepared)),
                        lambda: run(fallback, fallback.prepared(mech_params, queue_max)),
                        lambda: run(mechanism, prepared))


def _advance(mechanism, config, params, settings, mech_params, spatial, with_inputs=False, policy=backend.AUTO):
    """step of a batch with its mechanism's params as `fn` takes them (`with_form`)."""
    search = spatial.search(config.n_robots)
    return lambda state, t: _step_at(state, t, settings, mech_params, mechanism, config, params, search, with_inputs,
                                     policy)


@partial(jax.jit, static_argnums=(0, 1, 2, 3, 4, 5))
def _simulate(mechanism, config, early_stop, chunk_steps, execution, late, settings, keys, per_run, params,
              lengths):
    """`simulate` of a flat batch, already padded to `batch_layout`'s size.

    `per_run` = (mech_params, run_params), each with the batch's leading axis (or None);
    `lengths` = (n_steps, late_steps), int32 scalars, traced: one compiled kernel serves
    every duration (and late window; `late` says whether there is one).

    Each device (`shard_map` over the batch mesh) simulates its share of the runs, with
    a block size block after block, each block through all its steps before the next one
    starts, so that a step's intermediates stay in cache. Each run's arithmetic is the
    same whatever the blocking and the device count (tested). The step's conditionals
    (`lax.cond` on a predicate over its swarms) are then each device's own: with the
    batch split by sharding constraints instead, every predicate was reduced across the
    devices at every step (a batch of 512 runs on two CPU devices ran at 0.44 x the rate
    of a batch of 1024 in blocks).
    """
    b = keys.shape[0]
    padded, n_blocks = batch_layout(b, execution)
    assert padded == b, (b, padded)  # simulate pads
    rollout = partial(_rollout, mechanism, config, early_stop, chunk_steps, params=params, lengths=lengths,
                      late=late, policy=execution.policy, spatial=execution.spatial)
    return _spread(lambda inputs: rollout(*inputs), (settings, keys, per_run), execution, n_blocks)


def _spread(fn, inputs, execution: devices.Execution, n_blocks: int | None):
    """`fn` of a pytree `inputs` of runs (leading batch axis, already padded to
    `batch_layout`'s size) to a pytree of results with that axis: each device's share
    (`shard_map` over the batch mesh), block after block (`lax.map`; the whole share at
    once without a block size)."""
    def local(inputs):  # one device's runs
        if n_blocks is None:
            return fn(inputs)
        size = jax.tree_util.tree_leaves(inputs)[0].shape[0] // n_blocks
        blocks = jax.tree_util.tree_map(lambda x: x.reshape((n_blocks, size) + x.shape[1:]), inputs)
        out = jax.lax.map(fn, blocks)
        return jax.tree_util.tree_map(lambda x: x.reshape((n_blocks * size,) + x.shape[2:]), out)

    if not execution.shard:
        return local(inputs)
    spec = PartitionSpec(devices.BATCH)
    return devices.gather_results(jax.shard_map(local, mesh=devices.mesh(), in_specs=(spec,), out_specs=spec,
                                                check_vma=False)(inputs))


def _rollout(mechanism, config, early_stop, chunk_steps, settings, keys, per_run, params, lengths, late,
             policy=backend.AUTO, spatial: Spatial = Spatial()):
    """One batched rollout from the initial states to the RunResult (traced inside `_simulate`)."""
    mech_params, run_params = per_run
    states, trackers, settings = start(keys, settings, config, params, run_params, spatial)
    if run_params:  # (B,) values broadcast against the batch-last axis of every step array
        params = params.replace(**run_params)
    n_steps, late_steps = lengths
    late_steps = late_steps if late else None
    late_after = None if late_steps is None else n_steps - late_steps
    init_states, init_trackers = states, trackers

    def run(mechanism, mech_params):
        advance = _advance(mechanism, config, params, settings, mech_params, spatial, policy=policy)
        init = (init_states.replace(memory=initial_memory(mechanism, mech_params, config.n_robots, keys.shape[0])),
                init_trackers)

        body = _tracked(advance, settings.dominant, late_after)
        if not early_stop:
            states, trackers = jax.lax.fori_loop(0, n_steps, body, init)
            steps = jnp.full(keys.shape[:1], n_steps, jnp.int32)
        else:
            def cond(c):
                t0, states, trackers = c
                return (t0 < n_steps) & ~jnp.all(_finished(trackers, states, mechanism.absorbing))

            def chunk_body(c):
                t0, states, trackers = c
                return t0 + chunk_steps, *_chunk_of(body, (states, trackers), t0, chunk_steps, n_steps)

            t_end, states, trackers = jax.lax.while_loop(cond, chunk_body, (jnp.int32(0), *init))
            steps = jnp.full(keys.shape[:1], jnp.minimum(t_end, n_steps), jnp.int32)

        return _results(trackers, states.opinion, settings.dominant, steps, config.dt, late_steps, states.overflows)

    return with_form(mechanism, mech_params, config.queue_size, run)


def _tracked(advance, dominant, late_after=None):
    """`body(t, (states, trackers))`: the batch one step on from step t, its metrics tracked."""
    def body(t, carry):
        states, trackers = carry
        states = advance(states, t)
        return states, track(trackers, states.opinion, dominant, t + 1, late_after)
    return body


def _chunk_of(body, carry, t0, chunk_steps: int, n_steps):
    """`carry` after the `chunk_steps` steps of `body` from step t0 (none past n_steps)."""
    def guarded(carry, t):
        return jax.lax.cond(t < n_steps, lambda c: body(t, c), lambda c: c, carry), None
    return jax.lax.scan(guarded, carry, t0 + jnp.arange(chunk_steps))[0]


def bucket_sizes(batch: int, execution: devices.Execution) -> list[int]:
    """The batch sizes early stop by compaction runs a batch of `batch` runs in, largest
    first: its padded size, then a quarter of it at a time (each padded as
    `batch_layout` pads), down to the smallest share of the devices. A fixed ladder of
    sizes, so that each compiles once."""
    sizes, runs = [], batch
    while True:
        size = batch_layout(runs, execution)[0]
        if sizes and size >= sizes[-1]:
            return sizes
        sizes.append(size)
        runs = -(-runs // 4)


def _compacted(mechanism, settings, keys, config: SimConfig, params: ModelParams, n_steps: int, mech_params,
               run_params, chunk_steps: int, execution: devices.Execution) -> RunResult:
    """Early stop by compaction (Execution.compact): the batch's runs advance a chunk of
    `chunk_steps` at a time; after each chunk the runs whose metrics are final
    (`_finished`) or whose duration is over leave with their trackers and fraction
    correct, and the others go on, gathered into the smallest of `bucket_sizes` that
    holds them (padded by repeating the last). Each run's arithmetic is that of the
    rollout (the step index stays shared, so the periodic events fall on the same steps);
    steps and final fraction are those at the end of the run's own last chunk."""
    b = keys.shape[0]
    ladder = bucket_sizes(b, execution)
    carry = _begin(mechanism, config, execution.spatial, *devices.pad_to((settings, keys, (mech_params, run_params)),
                                                                         b, ladder[0]), params)
    active = np.arange(b)  # the runs of the bucket's first entries
    fields = {f: np.zeros(b, np.int32) for f in ("consensus_step", "consensus_opinion", "correct_step", "steps",
                                                "overflows")}
    final = np.zeros(b, np.float32)
    t0 = 0
    while True:
        carry, trackers, done, frac = _chunk(mechanism, config, int(chunk_steps), execution, carry, params,
                                             jnp.int32(t0), jnp.int32(n_steps))
        t0 += chunk_steps
        done, trackers, frac = jax.tree_util.tree_map(lambda x: np.asarray(x)[:active.size], (done, trackers, frac))
        done = done | (t0 >= n_steps)  # at the end of the duration, every run is through
        leave = active[done]
        for f in ("consensus_step", "consensus_opinion", "correct_step"):
            fields[f][leave] = getattr(trackers, f)[done]
        fields["steps"][leave] = min(t0, n_steps)
        if carry.states.overflows is not None:
            fields["overflows"][leave] = np.asarray(carry.states.overflows)[:active.size][done]
        final[leave] = frac[done]
        keep = np.flatnonzero(~done)
        if keep.size == 0:
            break
        active = active[keep]
        size = min(x for x in ladder if x >= keep.size)  # the smallest bucket that holds them
        carry = _take(carry, jnp.asarray(np.concatenate([keep, np.repeat(keep[-1:], size - keep.size)])))
    tracker = Tracker(*(jnp.asarray(fields[f]) for f in ("consensus_step", "consensus_opinion", "correct_step")),
                      late_sum=jnp.zeros(b, jnp.float32))
    return _finish(tracker, jnp.asarray(final), settings.dominant, jnp.asarray(fields["steps"]), config.dt,
                   None if carry.states.overflows is None else jnp.asarray(fields["overflows"]))


@struct.dataclass
class _Carry:
    """What a compacted batch carries from chunk to chunk, leading batch axis on every
    leaf: the states (`_states_first`), trackers, settings and the runs' prepared
    mechanism params and per-run model values."""

    states: SwarmState
    trackers: Tracker
    settings: Setting
    mech_params: Any
    run_params: Any


def _states_first(states: SwarmState) -> SwarmState:
    """The kernel's states (batch axis last, keys first) with the batch axis first on every leaf
    (`vmap`'s layout)."""
    moved = jax.tree_util.tree_map(lambda x: jnp.moveaxis(x, -1, 0) if x.ndim > 1 else x, states.replace(key=None))
    return moved.replace(key=states.key)


def _states_last(states: SwarmState) -> SwarmState:
    """`_states_first` undone: the kernel's layout, the keys' batch axis kept first."""
    return batch_last(states.replace(key=None)).replace(key=states.key)


@partial(jax.jit, static_argnums=(0, 1, 2))
def _begin(mechanism, config, spatial, settings, keys, per_run, params) -> _Carry:
    """The carry of a compacted batch at its start (`start`; the params prepared once)."""
    mech_params, run_params = per_run
    states, trackers, _ = start(keys, settings, config, params, run_params, spatial)
    prepared = mechanism.prepared(mech_params, config.queue_size)
    states = states.replace(memory=initial_memory(mechanism, prepared, config.n_robots, keys.shape[0]))
    return _Carry(_states_first(states), trackers, settings, prepared, run_params)


_take = jax.jit(_runs_at)  # the runs idx of a compacted batch's carry


@partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _chunk(mechanism, config, chunk_steps, execution, carry: _Carry, params, t0, n_steps):
    """A compacted batch `chunk_steps` steps on from step t0 (none past n_steps): the new
    carry, and each run's trackers, whether its metrics are final, and its fraction correct."""
    b = jax.tree_util.tree_leaves(carry.trackers)[0].shape[0]
    _, n_blocks = batch_layout(b, execution)

    def block(carry: _Carry):
        p = params.replace(**carry.run_params) if carry.run_params else params
        settings = batch_last(carry.settings)
        advance = _advance(mechanism, config, p, settings, carry.mech_params, execution.spatial,
                           policy=execution.policy)

        states, trackers = _chunk_of(_tracked(advance, settings.dominant), (_states_last(carry.states), carry.trackers),
                                     t0, chunk_steps, n_steps)
        done = _finished(trackers, states, mechanism.absorbing)
        frac = jnp.mean(states.opinion == settings.dominant[None], axis=0)
        return carry.replace(states=_states_first(states), trackers=trackers), trackers, done, frac

    return _spread(block, carry, execution, n_blocks)


@partial(jax.jit, static_argnums=(4,))
def _finish(trackers, final, dominant, steps, dt, overflows):
    """The RunResult of a compacted batch (`_result_of`)."""
    return _result_of(trackers, final, dominant, steps, dt, None, overflows)


def _results(trackers: Tracker, opinion, dominant, steps, dt, late_steps=None, overflows=None) -> RunResult:
    """RunResult of a batch from its trackers and final opinions (N, B); `late_steps`, the
    late window's length in steps (traced), None without one; `overflows`, the runs'
    neighbour overflow counts (None without the grid)."""
    return _result_of(trackers, jnp.mean(opinion == dominant[None], axis=0), dominant, steps, dt, late_steps,
                      overflows)


def _result_of(trackers: Tracker, final, dominant, steps, dt, late_steps=None, overflows=None) -> RunResult:
    """`_results` with the final fractions correct (B,) given."""
    reached = trackers.consensus_step >= 0
    exit_ = trackers.correct_step >= 0
    return RunResult(
        consensus_time=jnp.where(reached, trackers.consensus_step * dt, jnp.nan),
        consensus_opinion=trackers.consensus_opinion,
        consensus_correct=reached & (trackers.consensus_opinion == dominant),
        correct_time=jnp.where(exit_, trackers.correct_step * dt, jnp.nan),
        exit=exit_,
        final_correct_fraction=final,
        late_correct_fraction=trackers.late_sum / late_steps if late_steps is not None else final,
        steps=steps,
        neighbour_overflows=jnp.zeros_like(steps) if overflows is None else overflows,
    )


def trajectory(
    mechanism: Mechanism,
    setting: Setting,
    key: jax.Array,
    config: SimConfig,
    params: ModelParams,
    duration: float,
    mech_params: Any = None,
    execution: devices.Execution | None = None,
) -> tuple[Trace, RunResult]:
    """Simulate ONE setting (unbatched) and return its per-step Trace and result
    (`execution`: its backend policy and spatial layer; default: the process's)."""
    n_steps = config.n_steps(validate_duration(duration))
    batch = jax.tree_util.tree_map(lambda x: x[None], setting)
    mp = None if mech_params is None else jax.tree_util.tree_map(lambda x: x[None], mech_params)
    execution = (execution or devices.default_execution()).resolved()
    unsure = _unsure_before_launch(mechanism, mp, config.queue_size)

    def call(spatial):  # the run with the spatial layer `spatial`
        run = lambda form, s, k, p, _: _trajectory(form, config, n_steps, execution.policy, spatial, s, k, p,  # noqa: E731
                                                   params)
        return (run(mechanism, batch, key[None], mp, None) if unsure is None
                else by_form(mechanism, unsure, batch, key[None], mp, None, run))  # one run: one call

    def with_spatial(spatial, _=None):  # the run, again with larger capacities while it overflows
        out = call(spatial)
        return _rerun(out, out[1].neighbour_overflows, spatial, config.n_robots, with_spatial, whole=True)

    first = call(execution.spatial)
    counts = first[1].neighbour_overflows  # the first attempt's, kept
    trace, result = _rerun(first, counts, execution.spatial, config.n_robots, with_spatial, whole=True)
    return (jax.tree_util.tree_map(lambda x: x[..., 0], trace),
            jax.tree_util.tree_map(lambda x: x[0], result.replace(neighbour_overflows=counts)))


@partial(jax.jit, static_argnums=(0, 1, 2, 3, 4))
def _trajectory(mechanism, config, n_steps, policy, spatial, settings, keys, mech_params, params):
    states, trackers, settings = start(keys, settings, config, params, spatial=spatial)

    def run(mechanism, mech_params):
        advance = _advance(mechanism, config, params, settings, mech_params, spatial, with_inputs=True,
                           policy=policy)
        states0 = states.replace(memory=initial_memory(mechanism, mech_params, config.n_robots, keys.shape[0]))

        def body(carry, t):
            states, trackers = carry
            states, (decided, inputs) = advance(states, t)
            trackers = track(trackers, states.opinion, settings.dominant, t + 1)
            # inputs (N, B, 4) -> (N, 4, B), like the other per-robot fields
            trace = Trace(states.body.position, states.body.heading, states.opinion, decided,
                          jnp.moveaxis(inputs, 1, -1))
            return (states, trackers), trace

        (end, trackers_end), trace = jax.lax.scan(body, (states0, trackers), jnp.arange(n_steps))
        steps = jnp.full(keys.shape[:1], n_steps, jnp.int32)
        return trace, _results(trackers_end, end.opinion, settings.dominant, steps, config.dt, overflows=end.overflows)

    return with_form(mechanism, mech_params, config.queue_size, run)
