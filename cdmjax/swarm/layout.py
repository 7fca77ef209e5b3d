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
    the same either way. `live` None: `fn(*args)` inline.
    """
    if live is None:
        return fn(*args)
    shapes = jax.eval_shape(fn, *args)

    def never(*_):
        return jax.tree_util.tree_map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    return jax.lax.cond(live, fn, never, *args)


def few(mask: jnp.ndarray, capacity: int, per_word: int = 4):
    """The flat indices of the few True entries of a bool mask (N, B), in `capacity` slots.

    Returns (index, fits): `index` (capacity,) int32, every True entry's flat index
    (row * B + column) once, in some order, then mask.size in the unused slots; `fits`,
    a traced bool, says the entries fitted: at most `capacity` of them, and at most
    `per_word` in each run of 32 columns of a row. Where `fits` is false, `index` is
    incomplete and the caller takes another path.

    Written out because `jnp.nonzero(size=...)` scatters every entry of the mask, one at a
    time on XLA's CPU backend (13-15 % of a simulation step at N x B = 5120); this packs
    the mask into 32-bit words and finds each slot's word by comparing the words'
    running counts, elementwise.
    """
    n, b = mask.shape
    pad = -b % 32
    wide = jnp.pad(mask, ((0, 0), (0, pad))) if pad else mask
    row_words = (b + pad) // 32
    bits = jnp.arange(32, dtype=jnp.uint32)
    words = jnp.sum(wide.reshape(n, row_words, 32).astype(jnp.uint32) << bits, axis=-1, dtype=jnp.uint32).reshape(-1)
    count = jax.lax.population_count(words).astype(jnp.int32)
    through = jnp.cumsum(count)  # entries in words 0..w
    slot = jnp.arange(capacity, dtype=jnp.int32)
    w = jnp.minimum(jnp.sum(through[None, :] <= slot[:, None], axis=1), words.shape[0] - 1)  # the slot's word
    rank = slot - (through[w] - count[w])  # the slot's entry is its word's rank-th set bit
    x = words[w]
    for r in range(per_word - 1):
        x = jnp.where(rank > r, x & (x - jnp.uint32(1)), x)  # clear the lowest set bit
    column = 31 - jax.lax.clz(x & (~x + jnp.uint32(1))).astype(jnp.int32)  # that of the lowest set bit
    index = jnp.where(slot < through[-1], (w // row_words) * b + (w % row_words) * 32 + column, mask.size)
    return index.astype(jnp.int32), (through[-1] <= capacity) & (jnp.max(count) <= per_word)
