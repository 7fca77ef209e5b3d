"""The CPU forms of the backend seam (cdmjax/swarm/backend.py): the same values as the
plain forms, bit for bit, in the shapes XLA's CPU backend runs fastest.

Each function here is reached through `backend.Forms` when the policy is "cpu"; its
plain form is named in its docstring. It imports nothing of the model but its leaf
numerics: what a form needs of the model comes in as arguments. Why each pays on a CPU is said where it is
defined; the measurements behind them are in the performance notes.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from cdmjax.swarm.layout import filled_slots, trailing
from cdmjax.swarm.numerics import TWO_PI as _TWO_PI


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


def once_pair(live, fn, *args):
    """`once` of a function returning two float32 arrays of one shape, the pair leaving
    the conditional as one complex64 array: the step's two uniforms come from one hash
    (130 integer operations an element), which XLA computed again in each of its eight
    consumers (+25 % for the step) and, as two outputs, once in each output's fusion."""
    both = once(live, lambda *a: jax.lax.complex(*fn(*a)), *args)
    return jnp.real(both), jnp.imag(both)


def log1p(x: jnp.ndarray) -> jnp.ndarray:
    """jnp.log1p(x), computed in a kernel of its own (a conditional's branch; the other
    branch, taken only for x < -1, gives the same NaNs): fused into the step's large
    elementwise kernels, XLA's CPU backend evaluated log1p one lane at a time."""
    return jax.lax.cond(jnp.all(x >= -1), jnp.log1p, lambda x: jnp.where(x < -1, jnp.nan, jnp.log1p(x)), x)


def wrap_shifted(x: jnp.ndarray) -> jnp.ndarray:
    """`x % (2 pi) - pi` for x = a + pi (float32), bit for bit: the plain angle wrap.

    XLA's CPU backend lowers `%` on floats to one scalar fmodf call per element (about
    13 ns here). For |x| < 4 pi, every angle the walk produces, the same remainder is
    computed elementwise: fmod(x, y) is x for |x| < y and x -+ y for y <= |x| < 2y,
    exact (Sterbenz); anything else (a NaN, an angle beyond) takes the `%` path.
    """
    def elementwise(x):
        fm = jnp.where(jnp.abs(x) < _TWO_PI, x, x - jnp.sign(x) * _TWO_PI)  # fmod (up to the sign of a zero)
        return jnp.where((fm != 0) & (fm < 0), fm + _TWO_PI, fm) - jnp.pi

    return jax.lax.cond(jnp.all(jnp.abs(x) < 2 * _TWO_PI), elementwise, lambda x: x % _TWO_PI - jnp.pi, x)


def tiles(pattern: jnp.ndarray, ix: jnp.ndarray, iy: jnp.ndarray, gather) -> jnp.ndarray:
    """The CPU form of `Forms.tiles` (plain form: `gather()`, pattern[ix, iy] as int32).

    Each row of the pattern as a bit mask, the robot's row picked by G selects, its tile
    by a shift: elementwise over the batch, where a gather is one scalar load per robot.
    The masks depend on the pattern only; XLA hoists them out of a rollout's loop. Rows
    of more than 31 tiles do not fit an int32 mask: those patterns take the gather.
    """
    g, nb = pattern.shape[0], pattern.ndim - 2
    if g > 31:
        return gather()
    rows = jnp.sum(pattern.astype(jnp.int32) << trailing(jnp.arange(g, dtype=jnp.int32), nb)[None], axis=1)
    row = jnp.zeros_like(ix)
    for r in range(g):
        row = jnp.where(ix == r, rows[r][None], row)
    return (row >> iy) & 1


def deliver_round(queue_ids, queue_ops, queue_quals, queue_count, opinion, heard, refresh: bool, quality, live):
    """The CPU form of `Forms.deliver_round` (its plain form is written there): the queues'
    (ids, ops, quals, count) after a broadcast round in which robot i hears robot j where
    `heard[i, j]`.

    Every (robot, slot, sender) test is done slot by slot on (N, N, *b) arrays: as one
    reduction over (N, Q, N, *b), XLA fused the pair distances and the insertion order
    into it and recomputed them for every slot (a broadcast round 4 x slower). The new
    senders' target slots and the entries each slot takes are computed `once` (XLA
    recomputed them, and the prefix sum behind them, in each of their consumers), the
    prefix sum unrolled over senders and each new entry's id and opinion packed into one
    int, so that everything stays elementwise over the batch axis.
    """
    n, q = queue_ids.shape[:2]
    nb = queue_ids.ndim - 2
    ids = trailing(jnp.arange(n, dtype=jnp.int32), nb)  # (N, 1...)
    full = filled_slots(q, queue_count)
    holds = [(queue_ids[:, s][:, None] == ids[None]) & full[:, s][:, None] for s in range(q)]  # j in slot s
    known = functools.reduce(jnp.logical_or, holds)  # (N, N, *b): j holds a slot of i's queue
    if refresh:  # a known sender's slot takes what it sends now (its slot and the insertion order stay)
        def refreshed(heard, queue_ids, full):  # (N, Q, *b): the opinion + 1 (0: none) and quality it sent
            return _picks(lambda j: heard[:, j][:, None] & (queue_ids == j) & full, opinion + 1, quality, n)

        sent, sent_quality = once(live, refreshed, heard, queue_ids, full)
        queue_ops = jnp.where(sent > 0, sent - 1, queue_ops)
        if quality is not None:
            queue_quals = jnp.where(sent > 0, sent_quality, queue_quals).astype(queue_quals.dtype)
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
    entry = ids * 2 + opinion + 1  # a new sender's id and opinion in one int (> 0)
    slots = trailing(jnp.arange(q, dtype=jnp.int32), nb)[None]  # (1, Q, 1...)
    got, got_quality = once(live, lambda target: _picks(lambda j: target[:, j][:, None] == slots, entry, quality, n),
                            target)  # (N, Q, *b): the new sender's entry (0: none) and quality each slot takes
    any_hit = got > 0
    queue_quals = (jnp.where(any_hit, got_quality, queue_quals).astype(queue_quals.dtype) if quality is not None
                   else queue_quals)
    return (jnp.where(any_hit, (got - 1) >> 1, queue_ids), jnp.where(any_hit, (got - 1) & 1, queue_ops),
            queue_quals, queue_count + n_new.astype(jnp.int32))


def _picks(onehot, values, quality, n: int):
    """(picked, picked_quality), each (N, Q, *b): values[j] (0 where none) and quality[j]
    (None without qualities) of the one sender j per (robot, slot) with onehot(j), an
    (N, Q, *b) bool mask for sender j, true for at most one j per entry. Sender by sender,
    elementwise: as a masked sum over senders per slot, XLA's CPU reduction over the
    middle axis ran lane by lane."""
    picked = jnp.zeros(onehot(0).shape, values.dtype)
    picked_q = None if quality is None else jnp.zeros(picked.shape, quality.dtype)
    for j in range(n):
        hit = onehot(j)
        picked = jnp.where(hit, values[j][None], picked)
        if quality is not None:
            picked_q = jnp.where(hit, quality[j][None], picked_q)
    return picked, picked_q


REACH_SLOTS = 3  # robots within reach that `within_reach` traces a robot's rays against
# How far beyond the rays' reach (m) a robot still counts as within it, so that one
# further away cannot give a hit within ray_range whatever float32 rounds (~1e-7 m).
_REACH_MARGIN = 1e-3


def within_reach(position, reach, robot_radius, trace, all_pairs, d_wall, live):
    """The CPU form of `Forms.nearest_hits` (plain form: `all_pairs()`). Every ray's
    distance to the nearest wall (`d_wall`) or robot, (R, N, *batch), traced only
    against the robots within `reach` of each robot, or `all_pairs()` for a batch where
    one has more than REACH_SLOTS of them (`live`: `once`'s predicate).

    A hit at distance s along a ray lies on the body of a robot whose centre is within
    s + robot_radius, so robots beyond `reach` = ray_range + robot_radius give hits
    beyond ray_range only; they are left out (their hits read _FAR). Those within reach are
    the set bits of int32 masks, one per 32 robots; the lowest, next and highest set
    bits are the slots, traced by `trace` on offsets computed as all pairs compute them,
    so a hit within ray_range is the same float. At 20 robots a robot has one within
    reach 15 % of the time, two 0.7 %, three 1e-4, and four never in 430 k polls.
    """
    n, nb = position.shape[0], position.ndim - 2
    px, py = position[:, 0], position[:, 1]  # (N, *batch)
    ids = trailing(jnp.arange(n, dtype=jnp.int32), nb)
    reach2 = (reach + _REACH_MARGIN) ** 2

    def within(px, py):  # one robot j at a time, elementwise over (i, *batch): no (N, N) array
        words = []
        for first in range(0, n, 32):
            bits = jnp.zeros(px.shape, jnp.int32)
            for j in range(first, min(n, first + 32)):
                rx, ry = px[j][None] - px, py[j][None] - py
                bits = bits | (((rx * rx + ry * ry <= reach2) & (ids != j)).astype(jnp.int32) << (j - first))
            words.append(bits)
        return words

    # only the masks: with the slots as outputs too, XLA copied the loop into each
    words = once(live, within, px, py)
    count = functools.reduce(jnp.add, [jax.lax.population_count(w) for w in words])
    low = _bit_index(words)
    rest = [jnp.where(low // 32 == k, w & (w - 1), w) for k, w in enumerate(words)]  # the lowest bit cleared
    slots = [low, _bit_index(rest), _bit_index(words, highest=True)]  # robot indices; past the count masked

    def centres(slots, px, py):  # each slot's centre, by selects over j (a gather is a scalar load a robot)
        out = []
        for j_k in slots:
            cx, cy = px, py
            for j in range(n):
                cx, cy = jnp.where(j_k == j, px[j][None], cx), jnp.where(j_k == j, py[j][None], cy)
            out.append((cx, cy))
        return out

    def nearby():
        picked = once(live, centres, slots, px, py)
        rx = jnp.stack([cx - px for cx, _ in picked], axis=1)  # (i, slot, *batch), as pair_offsets
        ry = jnp.stack([cy - py for _, cy in picked], axis=1)
        c2 = (rx * rx + ry * ry - robot_radius**2)[None]
        others = trailing(jnp.arange(REACH_SLOTS), nb)[None] < count[:, None]
        return jnp.minimum(d_wall, jnp.min(trace(rx, ry, c2, others), axis=2))

    return jax.lax.cond(jnp.all(count <= REACH_SLOTS), nearby, all_pairs)


def _bit_index(words, highest: bool = False):
    """Index of the lowest (or highest) set bit of the int32 masks `words` (32 bits each,
    lowest first), elementwise; 32 * len(words) where none is set."""
    out = jnp.full(words[0].shape, 32 * len(words), jnp.int32)
    for k in (range(len(words)) if highest else reversed(range(len(words)))):
        w = words[k]
        out = jnp.where(w != 0, 32 * k + 31 - jax.lax.clz(w if highest else w & -w), out)
    return out



def decision_capacity(robots: int) -> int:
    """How many decisions a step of `robots` robots (all swarms of a block together)
    computes one by one; a step with more deciding robots decides all of them densely.
    Robots decide about once in 400 steps in the paper's model (13 of a block of 5120
    per step on average, at most 40 by a Poisson tail of 1e-9)."""
    return min(robots, 32 + robots // 64)


def few(mask: jnp.ndarray, capacity: int, per_word: int = 4):
    """The flat indices of the few True entries of a bool mask (N, B), in `capacity` slots.

    Returns (index, fits): `index` (capacity,) int32, every True entry's flat index
    (row * B + column) once, in some order, then mask.size in the unused slots; `fits`,
    a traced bool, says the entries fitted: at most `capacity` of them, and at most
    `per_word` in each run of 32 columns of a row. Where `fits` is false, `index` is
    incomplete and the caller takes another path.

    Written out because `jnp.nonzero(size=...)` scatters every entry of the mask, one at a
    time on XLA's CPU backend (13-15 % of a simulation step at N x B = 5120); this packs
    the mask into 32-bit words and scatters one mark per word that holds entries: work
    linear in the mask's size.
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
    # The slot's word: each word that holds entries marks its first slot with its index,
    # and a running maximum carries it over the word's other slots (O(words + capacity)).
    # Slots past the last entry get some word; their index is replaced below.
    first = jnp.where(count > 0, through - count, capacity)
    marks = jnp.zeros(capacity, jnp.int32).at[first].max(jnp.arange(words.shape[0], dtype=jnp.int32), mode="drop")
    w = jax.lax.cummax(marks)
    rank = slot - (through[w] - count[w])  # the slot's entry is its word's rank-th set bit
    x = words[w]
    for r in range(per_word - 1):
        x = jnp.where(rank > r, x & (x - jnp.uint32(1)), x)  # clear the lowest set bit
    column = 31 - jax.lax.clz(x & (~x + jnp.uint32(1))).astype(jnp.int32)  # that of the lowest set bit
    index = jnp.where(slot < through[-1], (w // row_words) * b + (w % row_words) * 32 + column, mask.size)
    return index.astype(jnp.int32), (through[-1] <= capacity) & (jnp.max(count) <= per_word)



def decide_few(dense, deciding, decide_at, base):
    """The CPU form of `Forms.decisions` (plain form: `dense()`, the mechanism on every
    robot): the deciding robots' new opinions, (N, *batch) int32, `base` in the other
    entries (which are not decisions).

    Robots decide rarely, so with one batch axis the mechanism runs only on the deciding
    robots, gathered into `decision_capacity` slots (`decide_at(robot, swarm)` hashes
    their keys and builds their inputs there); a step with more of them, a batch of
    another rank, or one where they do not fit `few`'s slots runs `dense`. Each decision
    is the same either way: the mechanism is a function of one robot's key, inputs and
    params.
    """
    capacity = decision_capacity(base.size)
    if base.ndim != 2 or capacity >= base.size:
        return dense()
    b = base.shape[1]
    flat, fits = few(deciding, capacity)

    def sparse():
        at = jnp.minimum(flat, base.size - 1)  # unused slots read the last robot; their results are dropped
        decided = decide_at(at // b, at % b)
        return base.reshape(-1).at[flat].set(decided, mode="drop").reshape(base.shape)

    return jax.lax.cond(fits, sparse, dense)
