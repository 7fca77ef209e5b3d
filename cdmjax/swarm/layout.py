"""The kernel's array layout: robot axis first, per-robot axes next, batch axes last.

Keeping the batch axis minor lets XLA vectorise every elementwise op over swarms,
and reductions over robots or rays run over major axes; a single swarm simply has no
batch axes. These helpers build the broadcastable constants such code needs, and
`once` keeps XLA from copying a large elementwise result into each of its users.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def trailing(x: jnp.ndarray, batch_ndim: int) -> jnp.ndarray:
    """`x` with `batch_ndim` singleton axes appended (to broadcast against batch axes)."""
    return x.reshape(x.shape + (1,) * batch_ndim)


def off_diagonal(n: int, batch_ndim: int) -> jnp.ndarray:
    """(N, N, 1...) bool, True where i != j: pairs of two different robots."""
    ids = jnp.arange(n)
    return trailing(ids[:, None] != ids[None, :], batch_ndim)


def once(live, fn, *args):
    """`fn(*args)` as one computation, however many consumers it has: where `live` (a
    traced bool, true wherever the kernel calls this) holds, else zeros of its shapes.

    XLA's CPU pipeline copies a large elementwise producer into each of its consumers'
    fusions; a conditional's branch is not fused into them, so its result is computed
    once and stored (`optimization_barrier`, which XLA's CPU pipeline drops, does not
    do this, and with identical branches XLA removes the conditional). The values are
    the same either way.
    """
    shapes = jax.eval_shape(fn, *args)

    def never(*_):
        return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    return jax.lax.cond(live, fn, never, *args)
