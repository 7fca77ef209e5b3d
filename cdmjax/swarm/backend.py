"""The seam between the model and the backend: the few operations of a step that take
another form on a CPU than on a GPU, and the policy that picks the forms.

The model's code calls these operations by name (`Forms.once`, `Forms.log1p`, ...); each
has a plain form, written as the model says it (what a GPU runs, and what to read
first), and a CPU form in `cdmjax/swarm/cpu.py` that computes the same bits in a shape
XLA's CPU backend runs faster. Every pair is bit-identical (tests/test_backend.py, and
`python -m experiments.fingerprint --check --policy plain` against the CPU's hashes).

| operation | plain form | CPU form (why) |
|---|---|---|
| `once(fn, *args)`, `once_pair` | `fn(*args)` | a conditional's branch, computed once and stored (XLA:CPU copies a large elementwise producer into each of its consumers) |
| `log1p(x)` | `jnp.log1p(x)` | in a kernel of its own (fused into large kernels, XLA:CPU evaluated it lane by lane) |
| `wrap_angle(a)` | `(a + pi) % 2 pi - pi` | the remainder by selects for the angles the walk produces (XLA:CPU calls fmodf once per element) |
| `threefry(k1, k2, x1, x2)` | jax.random's Threefry primitive | unrolled rounds (XLA:CPU lowers the primitive to a rolled loop) |
| `nearest_hits(...)` | every ray against every robot | against the 1-3 robots within reach (the rays' (R, N, N) intersection is most of a poll) |
| `decisions(...)` | the mechanism on every robot | on the deciding robots only, gathered (about one robot in 400 decides at a step) |

The policy is resolved once, where a batch's `Execution` is resolved: "auto" is "cpu" on
the CPU backend and "plain" on every other.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

PLAIN, CPU, AUTO = "plain", "cpu", "auto"
POLICIES = (PLAIN, CPU)
# Every operation with a backend form (Forms' methods); tests/test_backend.py checks each pair.
OPERATIONS = ("once", "once_pair", "log1p", "wrap_angle", "threefry", "nearest_hits", "decisions")
# The conditionals of one step under the plain policy, and why each remains: the step
# index is shared by the batch, so an event's work is skipped at the steps between.
PLAIN_STEP_CONDITIONALS = ("the proximity poll, every proximity_period", "the broadcast round, every broadcast_period")
# Those the grid adds (SimConfig.neighbours "grid"; the contact solver, body_model
# "contact", adds one a pass): each a batch's own, taken rarely.
PLAIN_GRID_CONDITIONALS = ("the rays' lists rebuilt, once a robot moved half the skin",
                           "the rays by all pairs, when a list or row overflowed",
                           "the broadcast round by all pairs, when a list or row overflowed")
_TWO_PI = np.float32(2 * np.pi)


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
            the predicate of `once`'s conditional, which XLA cannot fold away.
    """

    policy: str = PLAIN
    live: Any = None

    @property
    def cpu(self) -> bool:
        return self.policy == CPU

    def once(self, fn, *args):
        """`fn(*args)`, computed once for all its consumers."""
        if not self.cpu:
            return fn(*args)
        from cdmjax.swarm import cpu
        return cpu.once(self.live, fn, *args)

    def once_pair(self, fn, *args):
        """`fn(*args)`, a pair of float32 arrays of one shape, computed once for all their
        consumers (on a CPU stored as one complex64 array: as two arrays, each one's
        fusion computed the whole of `fn` again)."""
        if not self.cpu:
            return fn(*args)
        from cdmjax.swarm import cpu
        return cpu.once_pair(self.live, fn, *args)

    def log1p(self, x):
        """log(1 + x), elementwise (NaN below -1, whose sign bit may differ between the
        forms; the model evaluates it only on -u, u in [0, 1))."""
        if not self.cpu:
            return jnp.log1p(x)
        from cdmjax.swarm import cpu
        return cpu.log1p(x)

    def wrap_angle(self, a):
        """Angles wrapped to [-pi, pi): (a + pi) % (2 pi) - pi in float32."""
        x = jnp.asarray(a, jnp.float32) + jnp.pi
        if not self.cpu:
            return x % _TWO_PI - jnp.pi
        from cdmjax.swarm import cpu
        return cpu.wrap_shifted(x)

    def threefry(self, k1, k2, x1, x2):
        """Threefry-2x32 of the counters (x1, x2) under the key words (k1, k2), elementwise
        over broadcastable uint32 arrays: jax.random's default hash."""
        if self.cpu:
            from cdmjax.swarm import cpu
            return cpu.threefry2x32(k1, k2, x1, x2)
        from jax.extend.random import threefry2x32_p
        arrays = [jnp.asarray(v, jnp.uint32) for v in (k1, k2, x1, x2)]
        shape = jnp.broadcast_shapes(*(v.shape for v in arrays))
        return tuple(threefry2x32_p.bind(*(jnp.broadcast_to(v, shape) for v in arrays)))

    def nearest_hits(self, position, params, trace, all_pairs, d_wall):
        """Each ray's distance to the nearest wall or robot (R, N, *batch): `all_pairs()`
        (every robot against every robot), or the same within ray_range traced against
        the robots within reach (sensors.proximity's contract)."""
        if not self.cpu:
            return all_pairs()
        from cdmjax.swarm import cpu
        return cpu.within_reach(position, params, trace, all_pairs, d_wall, self)

    def decisions(self, dense, mechanism, deciding, words, queue, g, o, own_quality, mech_params, queue_max):
        """(N, *batch) int32 holding every deciding robot's new opinion: `dense()`, the
        mechanism on every robot, or the same decisions computed for the deciding ones."""
        if not self.cpu:
            return dense()
        from cdmjax.swarm import cpu
        return cpu.decide_few(dense, mechanism, deciding, words, queue, g, o, own_quality, mech_params, queue_max)


PLAIN_FORMS = Forms(PLAIN)


def forms(policy: str, t=None) -> Forms:
    """The forms of `policy` ("auto" resolved) for a step with index `t` (traced)."""
    policy = resolve(policy)
    if policy == PLAIN:
        return PLAIN_FORMS
    return Forms(CPU, jnp.asarray(0 if t is None else t) >= 0)
