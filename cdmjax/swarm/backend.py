"""The seam between the model and the backend: the few operations of a step that take
another form on a CPU than on a GPU, and the policy that picks the forms.

The model's code calls these operations by name, as functions of this module
(`backend.log1p`, `backend.tiles`, ...); each has a plain form, written as the model
says it (what a GPU runs, and what to read first), and a CPU form in
`cdmjax/swarm/cpu.py` that computes the same bits in a shape XLA's CPU backend runs
faster. Every pair is bit-identical (tests/test_backend.py, and
`python -m experiments.fingerprint --check --policy plain` against the CPU's hashes).
The model's functions take no backend argument: the step traces its body inside
`use(policy, t)`, which makes that policy's `Forms` the active ones for the trace.

| operation | plain form | CPU form (why) |
|---|---|---|
| `shared(fn)`: the values of the step that several of its parts read, each a model function declared with `@backend.shared` (`SHARED`: the step's uniforms, the ground readings, the robots within communication range, the rays' directions, the rays' offsets to every robot, a cell list's candidates) | the function | a conditional's branch, computed once and stored (XLA:CPU copies a large elementwise producer into each of its consumers) |
| `log1p(x)` | `jnp.log1p(x)` | in a kernel of its own (fused into large kernels, XLA:CPU evaluated it lane by lane) |
| `wrap_angle(a)` | `(a + pi) % 2 pi - pi` | the remainder by selects for the angles the walk produces (XLA:CPU calls fmodf once per element) |
| `threefry(k1, k2, x1, x2)` | jax.random's Threefry primitive | unrolled rounds (XLA:CPU lowers the primitive to a rolled loop) |
| `tiles(pattern, ix, iy)` | a gather of the tiles under the robots | each row a bit mask, picked by selects (a gather is one scalar load per robot) |
| `deliver_round(...)` | each slot's new sender found by a reduction over senders, its opinion gathered | slot by slot, senders unrolled, id and opinion packed in one int, the targets stored once (XLA:CPU recomputed the fused reduction for every slot) |
| `nearest_hits(...)` | every ray against every robot | against the 1-3 robots within reach (the rays' (R, N, N) intersection is most of a poll) |
| `decisions(...)` | the mechanism on every robot | on the deciding robots only, gathered (about one robot in 400 decides at a step) |

The policy is resolved once, where a batch's `Execution` is resolved: "auto" is "cpu" on
the CPU backend and "plain" on every other. Outside `use`, the plain forms are active.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp

from cdmjax.swarm import cpu, layout, numerics
from cdmjax.swarm.numerics import TWO_PI

PLAIN, CPU, AUTO = "plain", "cpu", "auto"
POLICIES = (PLAIN, CPU)
# Every operation with a backend form (Forms' methods); tests/test_backend.py checks each pair.
OPERATIONS = ("shared", "log1p", "wrap_angle", "threefry", "tiles", "nearest_hits", "deliver_round",
              "decisions")
# The conditionals of one step under the plain policy, and why each remains: the step
# index is shared by the batch, so an event's work is skipped at the steps between.
PLAIN_STEP_CONDITIONALS = ("the proximity poll, every proximity_period", "the broadcast round, every broadcast_period")
# The one the cell lists add (cdmjax/swarm/spatial.py): a batch's own, taken about every
# tenth step. A list or row that overflows has no fallback in the step: its run runs again.
PLAIN_GRID_CONDITIONALS = ("the rays' lists rebuilt, once a robot moved half the skin",)


def check(policy: str) -> str:
    """`policy` itself; ValueError for an unknown one (starts no backend)."""
    if policy != AUTO and policy not in POLICIES:
        raise ValueError(f"unknown backend policy {policy!r}; known: {', '.join((AUTO,) + POLICIES)}")
    return policy


def resolve(policy: str) -> str:
    """`policy` with "auto" replaced by the default backend's ("cpu" on a CPU, else "plain")."""
    if check(policy) == AUTO:
        return CPU if jax.default_backend() == "cpu" else PLAIN
    return policy


@dataclasses.dataclass(frozen=True)
class Forms:
    """The forms one step's backend-sensitive operations take.

    Attributes:
        policy: "plain" or "cpu".
        live: for the CPU forms, a traced bool that is true (the step passes `t >= 0`):
            the predicate of `shared`'s conditional, which XLA cannot fold away.
    """

    policy: str = PLAIN
    live: Any = None

    @property
    def cpu(self) -> bool:
        return self.policy == CPU

    def shared(self, fn, pair: bool = False):
        """`fn()`, a value that several parts of the step read, computed once for all its
        consumers; `pair`: `fn` returns two float32 arrays of one shape (on a CPU they
        leave the conditional as one complex64 array: as two arrays, each one's fusion
        computed the whole of `fn` again)."""
        if not self.cpu:
            return fn()
        return (cpu.once_pair if pair else cpu.once)(self.live, fn)

    def log1p(self, x):
        """log(1 + x), elementwise (NaN below -1, whose sign bit may differ between the
        forms; the model evaluates it only on -u, u in [0, 1))."""
        if not self.cpu:
            return jnp.log1p(x)
        return cpu.log1p(x)

    def wrap_angle(self, a):
        """Angles wrapped to [-pi, pi): (a + pi) % (2 pi) - pi in float32."""
        x = jnp.asarray(a, jnp.float32) + jnp.pi
        if not self.cpu:
            return x % TWO_PI - jnp.pi
        return cpu.wrap_shifted(x)

    def threefry(self, k1, k2, x1, x2):
        """Threefry-2x32 of the counters (x1, x2) under the key words (k1, k2), elementwise
        over broadcastable uint32 arrays: jax.random's default hash."""
        if self.cpu:
            return numerics.threefry2x32(k1, k2, x1, x2)
        from jax.extend.random import threefry2x32_p
        arrays = [jnp.asarray(v, jnp.uint32) for v in (k1, k2, x1, x2)]
        shape = jnp.broadcast_shapes(*(v.shape for v in arrays))
        return tuple(threefry2x32_p.bind(*(jnp.broadcast_to(v, shape) for v in arrays)))

    def tiles(self, pattern, ix, iy):
        """The colour (int32, 1 White) of tile (ix, iy) of a pattern (G, G, *batch) at tile
        indices (N, *batch) in [0, G): the ground under each robot."""
        def gather():
            g = pattern.shape[0]
            table = pattern.reshape((g * g,) + pattern.shape[2:])
            return jnp.take_along_axis(table, ix * g + iy, axis=0).astype(jnp.int32)

        if not self.cpu:
            return gather()
        return cpu.tiles(pattern, ix, iy, gather)

    def nearest_hits(self, position, reach, robot_radius, trace, all_pairs, d_wall):
        """Each ray's distance to the nearest wall or robot (R, N, *batch): `all_pairs()`
        (every robot against every robot), or the same within the rays' `reach` traced
        against the robots within it (sensors.proximity's contract)."""
        if not self.cpu:
            return all_pairs()
        return cpu.within_reach(position, reach, robot_radius, trace, all_pairs, d_wall, self.live)

    def deliver_round(self, queue_ids, queue_ops, queue_quals, queue_count, opinion, heard, refresh: bool, quality):
        """The queues' (ids, ops, quals, count) after a broadcast round in which robot i
        hears robot j where `heard[i, j]` ((N, N, *batch) bool; the rest as
        `messaging.deliver` takes them).

        A heard sender the queue holds keeps its slot (with `refresh`, the slot takes what
        it sends now); the new ones are inserted in index order, each at the next slot of
        the ring buffer, so that of more than Q new senders the last Q remain."""
        if self.cpu:
            return cpu.deliver_round(queue_ids, queue_ops, queue_quals, queue_count, opinion, heard, refresh, quality,
                                     self.live)
        n, q = queue_ids.shape[:2]
        nb = queue_ids.ndim - 2
        slots = jnp.arange(q, dtype=jnp.int32).reshape((1, q) + (1,) * nb)  # (1, s, 1...)
        senders = jnp.arange(n, dtype=jnp.int32).reshape((1, 1, n) + (1,) * nb)  # (1, 1, j, 1...)

        def read(values, j):  # (N, Q, *b): values of sender j[i, s] (j >= 0) of each swarm
            return jnp.take_along_axis(jnp.broadcast_to(values[:, None], j.shape), j, axis=0)

        full = layout.filled_slots(q, queue_count)  # (N, Q, *b): slot s holds an entry
        holds = (queue_ids[:, :, None] == senders) & full[:, :, None]  # (N, Q, N, *b): slot s holds sender j
        if refresh:  # a heard sender that a slot holds: the slot takes what it sends now
            again = jnp.any(holds & heard[:, None], axis=2)
            sender = jnp.maximum(queue_ids, 0)
            queue_ops = jnp.where(again, read(opinion, sender), queue_ops)
            if quality is not None:
                queue_quals = jnp.where(again, read(quality, sender), queue_quals).astype(queue_quals.dtype)
        new = heard & ~jnp.any(holds, axis=1)  # (N, N, *b): i hears j, whom its queue does not hold
        rank = jnp.cumsum(new, axis=1, dtype=jnp.int32) - 1  # among this round's new senders, in index order
        n_new = jnp.sum(new, axis=1, dtype=jnp.int32)
        kept = new & (rank >= (n_new - q)[:, None])  # the last Q of them
        target = jnp.where(kept, (queue_count[:, None] + rank) % q, q)  # (N, N, *b): new sender j's slot
        takes = target[:, None] == slots[:, :, None]  # (N, Q, N, *b): slot s takes new sender j
        taken = jnp.any(takes, axis=2)
        sender = jnp.sum(jnp.where(takes, senders, 0), axis=2, dtype=jnp.int32)  # the one j, 0 where none
        queue_ids = jnp.where(taken, sender, queue_ids)
        queue_ops = jnp.where(taken, read(opinion, sender), queue_ops)
        if quality is not None:
            queue_quals = jnp.where(taken, read(quality, sender), queue_quals).astype(queue_quals.dtype)
        return queue_ids, queue_ops, queue_quals, queue_count + n_new

    def decisions(self, dense, deciding, decide_at, base):
        """(N, *batch) int32 holding every deciding robot's new opinion (`deciding`, (N,
        *batch) bool; `base` elsewhere, which are not decisions): `dense()`, the
        mechanism on every robot, or the same decisions from `decide_at(robot, swarm)`
        (K,) int32 for index arrays (K,) of the deciding robots."""
        if not self.cpu:
            return dense()
        return cpu.decide_few(dense, deciding, decide_at, base)


PLAIN_FORMS = Forms(PLAIN)


def forms(policy: str, t=None) -> Forms:
    """The forms of `policy` ("auto" resolved) for a step with index `t` (traced)."""
    policy = resolve(policy)
    if policy == PLAIN:
        return PLAIN_FORMS
    return Forms(CPU, jnp.asarray(0 if t is None else t) >= 0)


_ACTIVE: contextvars.ContextVar[Forms] = contextvars.ContextVar("cdmjax_backend_forms", default=PLAIN_FORMS)


@contextlib.contextmanager
def use(policy: str, t=None):
    """The forms of `policy` ("auto" resolved) active for what is traced inside, for a
    step with index `t` (traced); yields them."""
    token = _ACTIVE.set(forms(policy, t))
    try:
        yield _ACTIVE.get()
    finally:
        _ACTIVE.reset(token)


def active() -> Forms:
    """The forms active here (the plain ones outside `use`)."""
    return _ACTIVE.get()


# The step's shared values: each model function declared with `shared`, by its qualified name.
SHARED: dict[str, Callable] = {}


def shared(*, pair: bool = False):
    """Declare a model function one of the step's shared values (a value that several
    parts of the step read): called, it is the seam operation `shared` of the active
    forms; plain, the function itself. Its arguments reach it as they are (the CPU's
    form closes over them: a Python number stays one, a traced value is an operand of
    its conditional). `pair`: it returns two float32 arrays of one shape."""
    def declare(fn):
        @functools.wraps(fn)
        def value(*args, **kwargs):
            return _ACTIVE.get().shared(lambda: fn(*args, **kwargs), pair)

        SHARED[f"{fn.__module__}.{fn.__qualname__}"] = fn
        return value

    return declare


# The operations as the model calls them: each in the active forms.
def log1p(x):
    return _ACTIVE.get().log1p(x)


def wrap_angle(a):
    return _ACTIVE.get().wrap_angle(a)


def threefry(k1, k2, x1, x2):
    return _ACTIVE.get().threefry(k1, k2, x1, x2)


def tiles(pattern, ix, iy):
    return _ACTIVE.get().tiles(pattern, ix, iy)


def nearest_hits(position, reach, robot_radius, trace, all_pairs, d_wall):
    return _ACTIVE.get().nearest_hits(position, reach, robot_radius, trace, all_pairs, d_wall)


def deliver_round(queue_ids, queue_ops, queue_quals, queue_count, opinion, heard, refresh, quality):
    return _ACTIVE.get().deliver_round(queue_ids, queue_ops, queue_quals, queue_count, opinion, heard, refresh, quality)


def decisions(dense, deciding, decide_at, base):
    return _ACTIVE.get().decisions(dense, deciding, decide_at, base)
