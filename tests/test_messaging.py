import functools

import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax.swarm import messaging


def empty(n, q=4):
    return messaging.empty(n, q)


def queue_of(queue, i):
    ids, ops, count = (np.asarray(x) for x in (queue.ids, queue.ops, queue.count))
    size = min(int(count[i]), ids.shape[1])
    # oldest first: when full, the oldest sits at count % Q
    order = [(int(count[i]) - size + k) % ids.shape[1] for k in range(size)]
    return [int(ids[i, s]) for s in order], [int(ops[i, s]) for s in order]


def one_round(queue, senders, opinion, n=8, listener=0, in_range=None):
    sender = np.zeros(n, bool)
    sender[list(senders)] = True
    lis = np.zeros(n, bool)
    lis[listener] = True
    in_range = np.ones((n, n), bool) if in_range is None else in_range
    return messaging.deliver(queue, jnp.asarray(opinion), jnp.asarray(sender), jnp.asarray(lis),
                             jnp.asarray(in_range))


def test_unique_senders_and_fifo_eviction():
    n = 8
    opinion = np.array([0, 1, 0, 1, 1, 0, 1, 0])
    q = empty(n)
    q = one_round(q, [1, 2], opinion)
    assert queue_of(q, 0) == ([1, 2], [1, 0])
    q = one_round(q, [1, 2, 3], opinion)  # 1 and 2 known: only 3 is new
    assert queue_of(q, 0) == ([1, 2, 3], [1, 0, 1])
    q = one_round(q, [4, 5], opinion)  # fifth sender evicts the oldest (1)
    assert queue_of(q, 0) == ([2, 3, 4, 5], [0, 1, 1, 0])
    q = one_round(q, [1], opinion)  # 1 was evicted, so it is new again and evicts 2
    assert queue_of(q, 0) == ([3, 4, 5, 1], [1, 1, 0, 1])
    # the robot never stores itself, and only listeners store anything
    q2 = one_round(empty(n), [0, 6], opinion, listener=0)
    assert queue_of(q2, 0) == ([6], [1])
    assert queue_of(q2, 6) == ([], [])


def test_more_new_senders_than_slots_keeps_the_last_ones():
    n = 8
    q = one_round(empty(n), [1, 2, 3, 4, 5, 6], np.arange(n) % 2)
    ids, _ = queue_of(q, 0)
    assert sorted(ids) == [3, 4, 5, 6] and len(set(ids)) == 4


def test_only_within_range():
    n = 4
    in_range = np.zeros((n, n), bool)
    in_range[0, 2] = True
    q = one_round(empty(n), [1, 2, 3], np.ones(n, int), n=n, in_range=in_range)
    assert queue_of(q, 0)[0] == [2]


def test_clear_empties_selected_queues():
    n = 3
    q = empty(n)
    sender = jnp.array([False, True, True])
    q = messaging.deliver(q, jnp.array([0, 1, 1]), sender, jnp.array([True, False, True]),
                          jnp.ones((n, n), bool))
    q = messaging.clear(q, jnp.array([True, False, False]))
    assert queue_of(q, 0) == ([], [])
    assert queue_of(q, 2) == ([1], [1])
    ops, _, size = messaging.view(q)
    assert np.asarray(size).tolist() == [0, 0, 1]


def test_refresh_updates_a_known_senders_opinion_in_place():
    n = 8
    q = one_round(empty(n), [1, 2], np.array([0, 1, 0, 1, 1, 0, 1, 0]))
    flipped = jnp.asarray(np.array([0, 0, 1, 1, 1, 0, 1, 0]))  # 1 and 2 changed their minds
    sender, lis = jnp.zeros(n, bool).at[jnp.array([1, 2, 3])].set(True), jnp.zeros(n, bool).at[0].set(True)
    kept = messaging.deliver(q, flipped, sender, lis, jnp.ones((n, n), bool), refresh=False)
    fresh = messaging.deliver(q, flipped, sender, lis, jnp.ones((n, n), bool), refresh=True)
    assert queue_of(kept, 0) == ([1, 2, 3], [1, 0, 1])  # first-heard opinions stay
    assert queue_of(fresh, 0) == ([1, 2, 3], [0, 1, 1])  # same slots and order, newer opinions


def test_qualities_travel_with_the_opinions():
    n = 6
    opinion = jnp.asarray(np.array([0, 1, 0, 1, 1, 0]))
    quality = jnp.asarray(np.linspace(0.1, 0.6, n), jnp.float32)
    sender, lis = jnp.ones(n, bool).at[0].set(False), jnp.zeros(n, bool).at[0].set(True)
    q = messaging.deliver(empty(n), opinion, sender, lis, jnp.ones((n, n), bool), quality=quality)
    ids = np.asarray(q.ids[0])
    np.testing.assert_allclose(np.asarray(q.quals[0]), np.asarray(quality)[ids])  # the last four senders
    newer = quality.at[ids[0]].set(0.95)
    kept = messaging.deliver(q, opinion, sender, lis, jnp.ones((n, n), bool), refresh=False, quality=newer)
    fresh = messaging.deliver(q, opinion, sender, lis, jnp.ones((n, n), bool), refresh=True, quality=newer)
    assert float(kept.quals[0, 0]) == float(quality[ids[0]]) and float(fresh.quals[0, 0]) == np.float32(0.95)
    cleared = messaging.clear(fresh, jnp.ones(n, bool))
    assert float(jnp.abs(cleared.quals).sum()) == 0.0


@pytest.mark.parametrize("batch", [(), (16,)])
def test_a_round_with_the_cpu_forms_is_the_plain_round(batch):
    """deliver in the CPU's form (slot by slot, senders unrolled, targets stored once)
    and in the plain form (reductions over senders, opinions gathered), as the simulator
    calls it: the same queues, round after round, with and without refreshes and
    qualities, a swarm alone or batched, the ring buffers wrapping."""
    from cdmjax.swarm import backend
    import jax

    r = np.random.default_rng(5)
    n, q = 12, 4
    queue = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x.reshape(x.shape + (1,) * len(batch)),
                                                              x.shape + batch), messaging.empty(n, q))
    for refresh in (False, True):
        for with_quality in (False, True):
            def round_in(policy, *x, refresh=refresh, with_quality=with_quality):
                with backend.use(policy, x[6]):
                    return messaging.deliver(*x[:5], refresh=refresh, quality=x[5] if with_quality else None)

            plain, cpu = (jax.jit(functools.partial(round_in, p)) for p in ("plain", "cpu"))
            a = c = queue
            for _ in range(8):
                op = jnp.asarray(r.integers(0, 2, (n,) + batch), jnp.int32)
                snd, lis = (jnp.asarray(r.random((n,) + batch) < 0.5) for _ in range(2))
                in_range = jnp.asarray(r.random((n, n) + batch) < 0.6)
                qual = jnp.asarray(r.random((n,) + batch), jnp.float32)
                a = plain(a, op, snd, lis, in_range, qual, jnp.int32(3))
                c = cpu(c, op, snd, lis, in_range, qual, jnp.int32(3))
                for f in ("ids", "ops", "quals", "count"):
                    np.testing.assert_array_equal(np.asarray(getattr(c, f)), np.asarray(getattr(a, f)), err_msg=f)
            assert int(np.asarray(a.count).max()) > 2 * q  # the rings wrapped
            assert (np.asarray(a.quals) > 0).any() == with_quality


def test_a_round_over_neighbour_lists_is_the_all_pairs_round():
    """deliver_heard from the senders a cell list finds within the communication range:
    the same queues as deliver over all pairs, round after round,
    batched, with and without refreshes and qualities, robots moving between rounds."""
    import jax

    from cdmjax.swarm import neighbours, sensors

    r = np.random.default_rng(7)
    n, q, b, size, comm = 40, 4, 6, 3.0, 0.7

    @functools.partial(jax.jit, static_argnames="refresh")  # one compiled round, as in the kernel
    def round_both_ways(a, c, pos, op, snd, lis, qual, refresh):
        found, overflow = neighbours.within(pos, comm, size, 4, 24, snd)
        in_range = sensors.pairwise_sq_distance(pos) <= comm ** 2
        return (messaging.deliver(a, op, snd, lis, in_range, refresh=refresh, quality=qual),
                messaging.deliver_heard(c, op, jnp.where(lis[:, None], found, n), refresh=refresh, quality=qual),
                overflow)

    for refresh, with_quality in ((False, False), (True, True), (True, False)):
        a = c = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x[..., None], x.shape + (b,)), messaging.empty(n, q))
        pos = jnp.asarray(r.uniform(0.05, size - 0.05, (n, 2, b)), jnp.float32)
        for _ in range(8):
            pos = jnp.clip(pos + jnp.asarray(r.normal(0, 0.1, (n, 2, b)), jnp.float32), 0.0, size)
            op = jnp.asarray(r.integers(0, 2, (n, b)), jnp.int32)
            snd, lis = (jnp.asarray(r.random((n, b)) < 0.5) for _ in range(2))
            qual = jnp.asarray(r.random((n, b)), jnp.float32) if with_quality else None
            a, c, overflow = round_both_ways(a, c, pos, op, snd, lis, qual, refresh)
            assert not np.any(np.asarray(overflow))
        for f in ("ids", "ops", "quals", "count"):
            np.testing.assert_array_equal(np.asarray(getattr(c, f)), np.asarray(getattr(a, f)), err_msg=f)
        assert int((np.asarray(a.count) > q).sum()) > 0  # queues did evict their oldest entries
