"""Opinion broadcast within the communication range and the unique-sender FIFO message queue."""

from __future__ import annotations

import functools
from typing import Any

import jax.numpy as jnp
from flax import struct

from cdmjax.swarm import backend
from cdmjax.swarm.layout import filled_slots, off_diagonal, trailing


@struct.dataclass
class Queue:
    """Every robot's message queue, a ring buffer of Q slots.

    Attributes:
        ids: (N, Q, *batch) int32 sender ids (-1 empty).
        ops: (N, Q, *batch) int32 their opinions.
        quals: (N, Q, *batch) float32 the quality estimates sent with them.
        count: (N, *batch) int32 insertions since the last clear: slots
            0..min(count, Q)-1 are filled.
    """

    ids: jnp.ndarray
    ops: jnp.ndarray
    quals: jnp.ndarray
    count: jnp.ndarray


@struct.dataclass
class Heard:
    """Who hears whom in one broadcast round, as the neighbour search found it
    (cdmjax/swarm/spatial.py): one of

    Attributes:
        mask: (N, N, *batch) bool, mask[i, j]: robot i hears robot j (all pairs).
        senders: (N, C, *batch) int32, the senders robot i hears, each once, in any
            order, n (the swarm size) in the other entries (a cell list).
    """

    mask: Any = None
    senders: Any = None


def heard_mask(sender, listener, in_range) -> jnp.ndarray:
    """(N, N, *batch) bool: listener i hears sender j != i within range (in_range (N, N, *batch))."""
    n, nb = sender.shape[0], sender.ndim - 1
    return listener[:, None] & sender[None, :] & in_range & off_diagonal(n, nb)


def receive(queue: Queue, opinion, heard: Heard, refresh: bool = False, quality=None) -> Queue:
    """The queues after a broadcast round from who hears whom (`deliver` from a mask,
    `deliver_heard` from the senders' lists: the same queues)."""
    if heard.senders is not None:
        return deliver_heard(queue, opinion, heard.senders, refresh, quality)
    return Queue(*backend.deliver_round(queue.ids, queue.ops, queue.quals, queue.count, opinion, heard.mask, refresh,
                                        quality))


def empty(n: int, q: int) -> Queue:
    """The empty queues of one swarm of n robots with Q = q slots."""
    return Queue(jnp.full((n, q), -1, jnp.int32), jnp.zeros((n, q), jnp.int32), jnp.zeros((n, q), jnp.float32),
                 jnp.zeros((n,), jnp.int32))


def filled(queue: Queue) -> jnp.ndarray:
    """(N, Q, *batch) bool: the slot holds an entry."""
    return filled_slots(queue.ids.shape[1], queue.count)


def deliver(queue: Queue, opinion, sender, listener, in_range, refresh: bool = False, quality=None) -> Queue:
    """Deliver one broadcast round of a swarm into every listener's queue.

    `queue.count` counts insertions since the last clear, and a new sender beyond Q
    overwrites the oldest. A sender already in the queue takes no new slot (unique
    senders); `refresh` says whether its entry takes the newer opinion. Several new senders in one round are inserted in index order.

    Args:
        queue: the queues before the round.
        opinion: (N, *batch) int32 current opinions, 0 or 1 (what a sender broadcasts;
            the CPU's form packs a sender's id and opinion into one int).
        sender: (N, *batch) bool, robot broadcasts this round.
        listener: (N, *batch) bool, robot stores what it receives this round.
        in_range: (N, N, *batch) bool, in_range[i, j]: j is within communication range of i.
        refresh: (static) overwrite a known sender's opinion (and quality) with the one
            it sends now (its slot and the insertion order stay); False keeps the
            first-heard entry.
        quality: (N, *batch) float32 quality estimates sent with the opinions; None sends
            none (the queues' qualities stay as they are, and no work is spent on them).
    Returns:
        the queues after the round (`backend.deliver_round`: who hears whom is the
        model's, the round's delivery into the ring buffers takes the backend's form).
    """
    return receive(queue, opinion, Heard(mask=heard_mask(sender, listener, in_range)), refresh, quality)


def clear(queue: Queue, mask) -> Queue:
    """Empty the queues of the robots in `mask` (N, *batch)."""
    return Queue(jnp.where(mask[:, None], -1, queue.ids), jnp.where(mask[:, None], 0, queue.ops),
                 jnp.where(mask[:, None], 0.0, queue.quals).astype(queue.quals.dtype), jnp.where(mask, 0, queue.count))


def view(queue: Queue, keep: int | None = None):
    """(opinions, qualities) with empty slots zeroed, and |Q|, for the decision inputs.

    `keep` (static; None: every entry, the model's decision): only the `keep` most
    recently inserted entries, oldest first, moved to slots 0..keep-1 (the others zeroed)
    and |Q| = min(entries, keep). With refresh off and a queue wide enough for every sender
    (Q >= N - 1), the queue is the original ARGoS code's list of the senders heard in one
    listening window, each once, in the order first heard (a sender is never inserted
    twice), and `keep` = 2 is what its decision rules read: the last two of that list
    (docs/fidelity.md, "VM against the original code")."""
    if keep is None:
        full = filled(queue)
        return (jnp.where(full, queue.ops, 0), jnp.where(full, queue.quals, 0.0).astype(queue.quals.dtype),
                jnp.minimum(queue.count, queue.ids.shape[1]))
    q, nb = queue.ids.shape[1], queue.ids.ndim - 2
    size = jnp.minimum(jnp.minimum(queue.count, q), keep)
    slots = trailing(jnp.arange(q, dtype=jnp.int32), nb)[None]  # (1, Q, 1...)
    source = ((queue.count - size)[:, None] + slots) % q  # insertion k sits in slot k % Q
    kept = slots < size[:, None]
    ops = jnp.where(kept, jnp.take_along_axis(queue.ops, source, axis=1), 0)
    quals = jnp.where(kept, jnp.take_along_axis(queue.quals, source, axis=1), 0.0).astype(queue.quals.dtype)
    return ops, quals, size


def deliver_heard(queue: Queue, opinion, heard, refresh: bool = False, quality=None) -> Queue:
    """`deliver` from the senders each listener heard: the same queues as `deliver` with
    the in_range, sender and listener masks that gave `heard`.

    heard: (N, C, *batch) int32, the senders robot i hears this round (within range,
    broadcasting, i listening, j != i), each once, in any order, n (the swarm size) in
    the other entries (neighbours.within). Of a round's new senders `deliver` keeps the
    last Q in index order, at the ranks n_new - 1, n_new - 2, ...: here the largest, the
    second largest, ... of them, Q maxima over the C entries, so that the work is
    O(C Q) a listener whatever the order. `queue` and `heard` may hold some listeners'
    rows only; `opinion` and `quality` are every robot's."""
    queue_ids, queue_ops, queue_quals, queue_count = queue.ids, queue.ops, queue.quals, queue.count
    n, q, nb = opinion.shape[0], queue_ids.shape[1], queue_ids.ndim - 2
    full = filled(queue)

    def of(values, j):  # (rows, *b) values of robots j (rows, *b), j < 0 read as robot 0
        return jnp.take_along_axis(values, jnp.maximum(j, 0), axis=0)

    holds = [heard == queue_ids[:, s][:, None] for s in range(q)]  # (rows, C, *b): entry c is slot s's sender
    known = functools.reduce(jnp.logical_or, [h & full[:, s][:, None] for s, h in enumerate(holds)])
    if refresh:  # a known sender's slot takes what it sends now (its slot and the insertion order stay)
        for s, h in enumerate(holds):
            hit = full[:, s] & jnp.any(h, axis=1)
            queue_ops = queue_ops.at[:, s].set(jnp.where(hit, of(opinion, queue_ids[:, s]), queue_ops[:, s]))
            if quality is not None:
                queue_quals = queue_quals.at[:, s].set(
                    jnp.where(hit, of(quality, queue_ids[:, s]), queue_quals[:, s]).astype(queue_quals.dtype))
    new = (heard < n) & ~known
    n_new = jnp.sum(new, axis=1, dtype=jnp.int32)  # (rows, *b)
    slots = trailing(jnp.arange(q, dtype=jnp.int32), nb)[None]  # (1, Q, 1...)
    below = jnp.full(n_new.shape, n, jnp.int32)
    for k in range(1, q + 1):  # the k-th largest new sender (-1: none), rank n_new - k, to its FIFO slot
        below = jnp.max(jnp.where(new & (heard < below[:, None]), heard, -1), axis=1)
        hit = (below >= 0)[:, None] & (slots == ((queue_count + n_new - k) % q)[:, None])
        queue_ids = jnp.where(hit, below[:, None], queue_ids)
        queue_ops = jnp.where(hit, of(opinion, below)[:, None], queue_ops)
        if quality is not None:
            queue_quals = jnp.where(hit, of(quality, below)[:, None], queue_quals).astype(queue_quals.dtype)
    return Queue(queue_ids, queue_ops, queue_quals, queue_count + n_new)
