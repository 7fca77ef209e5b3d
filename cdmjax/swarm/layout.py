"""The kernel's array layout: robot axis first, per-robot axes next, batch axes last.

Keeping the batch axis minor lets XLA vectorise every elementwise op over swarms,
and reductions over robots or rays run over major axes; a single swarm simply has no
batch axes. These helpers build the broadcastable constants such code needs.
"""

from __future__ import annotations

import jax.numpy as jnp


def trailing(x: jnp.ndarray, batch_ndim: int) -> jnp.ndarray:
    """`x` with `batch_ndim` singleton axes appended (to broadcast against batch axes)."""
    return x.reshape(x.shape + (1,) * batch_ndim)


def off_diagonal(n: int, batch_ndim: int) -> jnp.ndarray:
    """(N, N, 1...) bool, True where i != j: pairs of two different robots."""
    ids = jnp.arange(n)
    return trailing(ids[:, None] != ids[None, :], batch_ndim)


def filled_slots(q: int, count: jnp.ndarray) -> jnp.ndarray:
    """(N, Q, *batch) bool: slot s of a ring buffer of q slots holds an entry, for the
    insertion counts `count` (N, *batch) (slots 0..min(count, q)-1 are filled)."""
    return trailing(jnp.arange(q), count.ndim - 1)[None] < jnp.minimum(count, q)[:, None]
