"""The shared mechanism signature: what a robot knows when it decides."""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class DecisionInputs:
    """Inputs of one robot's decision at the end of its dissemination phase.

    Attributes:
        queue: (Q,) int32 opinions in the message queue (1 White, 0 Black); slots
            at index >= size hold 0. Slots fill 0, 1, ... and then wrap (FIFO).
        size: int32 |Q|, number of filled slots.
        w: fraction of White opinions in the queue, w(t) (0 when the queue is empty).
        l: normalised queue length l(t) = |Q| / Q_max.
        g: ground sensor g(t), 1 White, 0 Black (float).
        o: the robot's opinion before the decision, o(t-1) (float).
        quality: (Q,) float32 the quality estimates the queue's senders sent with their
            opinions (0 beyond size).
        own_quality: the robot's own quality estimate rho_hat of its last exploration.
    """

    queue: jnp.ndarray
    size: jnp.ndarray
    w: jnp.ndarray
    l: jnp.ndarray
    g: jnp.ndarray
    o: jnp.ndarray
    quality: jnp.ndarray
    own_quality: jnp.ndarray

    def features(self) -> jnp.ndarray:
        """The ANN input vector (w, l, g, o)."""
        return jnp.stack([self.w, self.l, self.g, self.o], axis=-1)


# A mechanism maps (key, inputs of ONE robot, params) to the new opinion (int32 0/1);
# one with a Memory maps (key, inputs, params, memory) to (opinion, memory).
MechanismFn = Callable[..., Any]


@dataclasses.dataclass(frozen=True)
class Memory:
    """What a mechanism remembers of one robot between its decisions, and how it changes.

    The memory is a pytree of arrays of one robot (a posterior's counts, say); the
    simulator keeps one per robot in the state and changes it only through these
    functions and the mechanism's own `fn`, which then takes the memory and returns it
    with the opinion: `fn(key, inputs, params, memory) -> (opinion, memory)`.

    Attributes:
        init: `init(params) -> memory`, a robot's memory at the start of a run (`params`
            as `fn` takes them, one run's; None for a rule without params).
        observe: None, or `observe(memory, g, params) -> memory`: applied at each of the
            robot's ground samples (every ground_period while it explores), `g` the
            reading, 1 White, 0 Black (float).
    """

    init: Callable[[Any], Any]
    observe: Callable[[Any, jnp.ndarray, Any], Any] | None = None


@dataclasses.dataclass(frozen=True)
class Mechanism:
    """A named decision mechanism.

    Attributes:
        name: registry name.
        fn: the jnp decision function, signature (key, inputs, params) -> opinion.
        absorbing: True when the mechanism returns o whenever every queue entry equals
            o (an empty queue included): a swarm in consensus whose queues all agree
            with it can then never leave it (simulator.absorbed; lets benchmarks stop
            such runs early). A consensus alone is not final even then: stale opposite
            entries may remain in the queues.
        modulated: the robots' dissemination lasts Exp(T_send * rho_hat) (direct
            modulation of positive feedback, every rule of the paper); False: Exp(T_send)
            whatever the quality (direct comparison, which sends the quality instead).
        uses_quality: the mechanism reads `quality` (the qualities its queue's senders
            sent); only then does the kernel carry qualities in the messages (a rule
            that reads it without this flag sees zeros). `own_quality` is always there.
        prepare: None, or `prepare(params, queue_max) -> params'`: what `fn` receives
            instead of one run's params, computed once per run before its first step
            (a network's decision table, say); `Mechanism.prepared` applies it.
        fallback: None, or the same rule computed the direct way, for the runs whose
            prepared form cannot be trusted to decide as it does: the runs for which
            `unsure(prepared params)` holds run `fallback` instead, on the unprepared
            params, chosen before launch where the params are known
            (`simulator.by_form`, `fitness.split_by_form`) and, where they are traced,
            for the whole block of runs holding one (`simulator.with_form`).
        unsure: with `fallback`, `unsure(one run's prepared params) -> bool`.
        memory: None, or the per-robot Memory the mechanism keeps (its `fn` then takes
            and returns it: Memory's signature).
    """

    name: str
    fn: MechanismFn
    absorbing: bool = False
    modulated: bool = True
    uses_quality: bool = False
    prepare: Callable[[Any, int], Any] | None = None
    fallback: "Mechanism | None" = None
    unsure: Callable[[Any], Any] | None = None
    memory: Memory | None = None

    def __post_init__(self):
        if (self.fallback is None) != (self.unsure is None):
            raise ValueError(f"mechanism {self.name!r}: fallback and unsure go together")
        if self.fallback is not None and (self.fallback.absorbing, self.fallback.modulated, self.fallback.uses_quality) != (
                self.absorbing, self.modulated, self.uses_quality):
            raise ValueError(f"mechanism {self.name!r}: its fallback {self.fallback.name!r} has other flags")
        if self.memory is not None and self.fallback is not None:
            raise ValueError(f"mechanism {self.name!r}: a mechanism with a memory has no fallback")

    def __call__(self, key, inputs, params=None, memory=None):
        """One robot's decision on its inputs, `params` as a run holds them (a genome,
        say): prepared here for a mechanism with a `prepare` (the kernel prepares once
        per run and calls `fn`), and decided by the fallback where that is unsure. A
        mechanism with a memory takes the robot's `memory` (default: `init`'s) and
        returns (opinion, memory)."""
        if self.memory is not None:
            params = self.prepared(params, inputs.queue.shape[-1], batched=False)
            memory = self.memory.init(params) if memory is None else memory
            return self.fn(key, inputs, params, memory)
        if self.prepare is None or params is None:
            return self.fn(key, inputs, params)
        prepared = self.prepare(params, inputs.queue.shape[-1])
        out = self.fn(key, inputs, prepared)
        if self.fallback is not None:
            out = jnp.where(self.unsure(prepared), self.fallback(key, inputs, params), out)
        return out

    def unsure_runs(self, prepared) -> jnp.ndarray:
        """(B,) bool: the runs of a batch of prepared params (leading axis B) whose
        prepared form is unsure (`unsure` of each); a mechanism with a fallback only."""
        return jax.vmap(self.unsure)(prepared)

    def unsure_params(self, params, queue_max: int) -> jnp.ndarray:
        """(B,) bool: `unsure_runs` of a batch of params as runs hold them (leading axis B)."""
        return self.unsure_runs(self.prepared(params, queue_max))

    def without_fallback(self) -> "Mechanism":
        """This mechanism deciding by its prepared form alone (for runs known to be sure,
        `simulator.by_form`; itself, as an equal copy, for a mechanism without a fallback)."""
        return dataclasses.replace(self, fallback=None, unsure=None)

    def prepared(self, params, queue_max: int, batched: bool = True):
        """`params` as `fn` takes them: `prepare` of each run's (leading batch axis unless
        not `batched`); unchanged without a `prepare`."""
        if self.prepare is None or params is None:
            return params
        if not batched:
            return self.prepare(params, queue_max)
        return jax.vmap(lambda p: self.prepare(p, queue_max))(params)


def make_inputs(queue: jnp.ndarray, size: jnp.ndarray, g, o, queue_max: int | None = None, quality=None,
                own_quality=None) -> DecisionInputs:
    """Build DecisionInputs from a queue and the robot's own sensors (virtual sensors w, l);
    the qualities default to 0."""
    queue = jnp.asarray(queue, jnp.int32)
    size = jnp.asarray(size, jnp.int32)
    qmax = queue.shape[-1] if queue_max is None else queue_max
    white = jnp.sum(queue * (jnp.arange(queue.shape[-1]) < size[..., None]), axis=-1)
    w = jnp.where(size > 0, white / jnp.maximum(size, 1), 0.0)
    quality = jnp.zeros(queue.shape, jnp.float32) if quality is None else jnp.asarray(quality, jnp.float32)
    own_quality = jnp.zeros(size.shape, jnp.float32) if own_quality is None else jnp.asarray(own_quality, jnp.float32)
    return DecisionInputs(
        queue=queue, size=size, w=w.astype(jnp.float32),
        l=(size / qmax).astype(jnp.float32),
        g=jnp.asarray(g, jnp.float32), o=jnp.asarray(o, jnp.float32),
        quality=quality, own_quality=own_quality,
    )


@functools.partial(jax.jit, static_argnums=(0, 2))
def unsure_of(mechanism: Mechanism, params, queue_max: int) -> jnp.ndarray:
    """`mechanism.unsure_params(params, queue_max)` (a leading batch axis B) compiled once
    per mechanism and shape: the host's check of a batch's params before launch (op by op
    every operation of the decision table's build would be dispatched on its own)."""
    return mechanism.unsure_params(params, queue_max)
