"""Opinion broadcast within the communication range and the unique-sender FIFO message queue."""

from __future__ import annotations

import functools

import jax.numpy as jnp
from flax import struct

from cdmjax.swarm.layout import off_diagonal, once, trailing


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


def empty(n: int, q: int) -> Queue:
    """The empty queues of one swarm of n robots with Q = q slots."""
    return Queue(jnp.full((n, q), -1, jnp.int32), jnp.zeros((n, q), jnp.int32), jnp.zeros((n, q), jnp.float32),
                 jnp.zeros((n,), jnp.int32))


def filled(queue: Queue) -> jnp.ndarray:
    """(N, Q, *batch) bool: the slot holds an entry."""
    q = queue.ids.shape[1]
    slots = trailing(jnp.arange(q), queue.count.ndim - 1)
    return slots[None] < jnp.minimum(queue.count, q)[:, None]


def deliver(queue: Queue, opinion, sender, listener, in_range, refresh: bool = False, quality=None,
            live=None) -> Queue:
    """Deliver one broadcast round of a swarm into every listener's queue.

    `queue.count` counts insertions since the last clear, and a new sender beyond Q
    overwrites the oldest. A sender already in the queue takes no new slot (unique
    senders); `refresh` says whether its entry takes the newer opinion. Several new senders in one round are inserted in index order.

    Args:
        queue: the queues before the round.
        opinion: (N, *batch) int32 current opinions (what a sender broadcasts).
        sender: (N, *batch) bool, robot broadcasts this round.
        listener: (N, *batch) bool, robot stores what it receives this round.
        in_range: (N, N, *batch) bool, in_range[i, j]: j is within communication range of i.
        refresh: (static) overwrite a known sender's opinion (and quality) with the one
            it sends now (its slot and the insertion order stay); False keeps the
            first-heard entry.
        quality: (N, *batch) float32 quality estimates sent with the opinions; None sends
            none (the queues' qualities stay as they are, and no work is spent on them).
        live: `layout.once`'s predicate (a traced true; the simulator passes its `t >= 0`):
            the new senders' target slots are then computed once and stored, where XLA
            recomputed them, and the prefix sum behind them, in each slot's consumers;
            None computes them inline. Same queues either way.
    Returns:
        the queues after the round.
    """
    queue_ids, queue_ops, queue_quals, queue_count = queue.ids, queue.ops, queue.quals, queue.count
    n, q = queue_ids.shape[:2]
    nb = queue_ids.ndim - 2
    ids = trailing(jnp.arange(n, dtype=jnp.int32), nb)  # (N, 1...)
    full = filled(queue)
    heard = listener[:, None] & sender[None, :] & in_range & off_diagonal(n, nb)  # (N, N, *b)
    # Every (robot, slot, sender) test is done slot by slot on (N, N, *b) arrays: as one
    # reduction over (N, Q, N, *b), XLA fused the pair distances and the insertion order
    # below into it and recomputed them for every slot (a broadcast round 4 x slower).
    holds = [(queue_ids[:, s][:, None] == ids[None]) & full[:, s][:, None] for s in range(q)]  # j in slot s
    known = functools.reduce(jnp.logical_or, holds)  # (N, N, *b): j holds a slot of i's queue
    if refresh:  # a known sender's slot takes what it sends now (updated in place: rebuilding the
        # opinion columns as per-slot lists for the inserts below measured 13 % slower per step)
        for s in range(q):
            upd = heard & holds[s]  # (N, N, *b): the heard sender j sits in slot s
            sent = _pick(upd, opinion + 1)  # its opinion + 1, 0 where none: one reduction, not two
            any_upd = sent > 0
            queue_ops = queue_ops.at[:, s].set(jnp.where(any_upd, sent - 1, queue_ops[:, s]))
            if quality is not None:
                queue_quals = queue_quals.at[:, s].set(
                    jnp.where(any_upd, _pick(upd, quality), queue_quals[:, s]).astype(queue_quals.dtype))
    new = heard & ~known
    # Order of insertion among this round's new senders: a prefix sum over senders,
    # unrolled (N is static) so that it stays elementwise over the batch axis.
    def targets(new):  # (N, N, *b): the slot of i's queue that new sender j goes to (q: none), and n_new
        counts, n_new = [], jnp.zeros(new.shape[:1] + new.shape[2:], jnp.int32)
        for j in range(n):
            n_new = n_new + new[:, j]
            counts.append(n_new)
        rank = jnp.stack(counts, axis=1) - 1
        keep = new & (rank >= (n_new - q)[:, None])  # only the last Q new ones survive
        return jnp.where(keep, (queue_count[:, None] + rank) % q, q), n_new

    target, n_new = once(live, targets, new)
    entry = ids * 2 + opinion + 1  # a new sender's id and opinion in one int (> 0): one reduction per slot
    new_ids, ops, quals = [], [], []
    for s in range(q):
        hit = target == s  # (N, N, *b): new sender j goes to slot s of i (at most one j)
        got = _pick(hit, entry)
        any_hit = got > 0
        new_ids.append(jnp.where(any_hit, (got - 1) >> 1, queue_ids[:, s]))
        ops.append(jnp.where(any_hit, (got - 1) & 1, queue_ops[:, s]))
        if quality is not None:
            quals.append(jnp.where(any_hit, _pick(hit, quality), queue_quals[:, s]).astype(queue_quals.dtype))
    queue_quals = jnp.stack(quals, axis=1) if quality is not None else queue_quals
    return Queue(jnp.stack(new_ids, axis=1), jnp.stack(ops, axis=1), queue_quals,
                 queue_count + n_new.astype(jnp.int32))


def _pick(onehot, values):
    """sum_j onehot[i, j] * values[j], (N, *b), for a mask with at most one j per i: the
    value of that j (0 where none); values (N, *b) broadcast over i."""
    zero = jnp.zeros((), values.dtype)
    return jnp.sum(jnp.where(onehot, values[None], zero), axis=1)


def clear(queue: Queue, mask) -> Queue:
    """Empty the queues of the robots in `mask` (N, *batch)."""
    return Queue(jnp.where(mask[:, None], -1, queue.ids), jnp.where(mask[:, None], 0, queue.ops),
                 jnp.where(mask[:, None], 0.0, queue.quals).astype(queue.quals.dtype), jnp.where(mask, 0, queue.count))


def view(queue: Queue):
    """(opinions, qualities) with empty slots zeroed, and |Q|, for the decision inputs."""
    full = filled(queue)
    return (jnp.where(full, queue.ops, 0), jnp.where(full, queue.quals, 0.0).astype(queue.quals.dtype),
            jnp.minimum(queue.count, queue.ids.shape[1]))
