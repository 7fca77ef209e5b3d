"""The original ARGoS code's message list, worked by hand (docs/fidelity.md, "VM against the
original code").

The original keeps every sender heard in one listening window once, in the order first
heard, and its decision rules read the last two of that list. In cdmjax that list is a
queue wide enough for every sender (Q >= N - 1, refresh off: nothing is ever evicted, so a
known sender is never inserted again) read through `messaging.view(queue, keep=2)`. The
`argos` presets' 2-slot ring instead evicts, and an evicted sender heard again is new."""

import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax.swarm import messaging

N = 8


def round_(queue, senders, opinion, listener=0):
    sender = np.zeros(N, bool)
    sender[list(senders)] = True
    lis = np.zeros(N, bool)
    lis[listener] = True
    return messaging.deliver(queue, jnp.asarray(opinion), jnp.asarray(sender), jnp.asarray(lis),
                             jnp.ones((N, N), bool))


def seen(queue, keep=None, robot=0):
    """The senders whose entries robot `robot`'s decision reads (the view of the queue
    with each entry's sender id in place of its opinion), and |Q|."""
    ids, _, size = messaging.view(queue.replace(ops=queue.ids), keep)
    size = int(size[robot])
    return [int(x) for x in np.asarray(ids)[robot, :size]], size


OPINION = np.array([0, 1, 0, 1, 1, 0, 1, 0])


def test_the_list_reads_the_two_senders_first_heard_last():
    q = messaging.empty(N, N - 1)
    q = round_(q, [1, 2], OPINION)  # both new, in index order
    assert seen(q, 2) == ([1, 2], 2)
    q = round_(q, [1, 2, 3], OPINION)  # 1 and 2 known: 3 is the only new one
    assert seen(q, 2) == ([2, 3], 2)
    q = round_(q, [4, 5], OPINION)
    assert seen(q, 2) == ([4, 5], 2)
    q = round_(q, [1, 2, 3, 4, 5], OPINION)  # everyone heard before: the list does not change
    assert seen(q, 2) == ([4, 5], 2)
    assert seen(q) == ([1, 2, 3, 4, 5], 5)  # the whole list, as the model's decision reads it
    q = round_(q, [6, 1], OPINION)  # 6 is new, 1 is not
    assert seen(q, 2) == ([5, 6], 2)


def test_the_two_slot_ring_takes_back_an_evicted_sender():
    """The same rounds in the `argos` presets' queue (Q = 2, first-heard entries kept)."""
    q = messaging.empty(N, 2)
    q = round_(q, [1, 2], OPINION)
    assert sorted(seen(q)[0]) == [1, 2]
    q = round_(q, [1, 2, 3], OPINION)  # 3 evicts 1
    assert sorted(seen(q)[0]) == [2, 3]
    q = round_(q, [4, 5], OPINION)
    assert sorted(seen(q)[0]) == [4, 5]
    q = round_(q, [1, 2, 3, 4, 5], OPINION)  # 1, 2, 3 were evicted: new again, the last two (2, 3) stay
    assert sorted(seen(q)[0]) == [2, 3]


def test_keep_reads_the_newest_entries_of_a_full_ring_oldest_first():
    q = messaging.empty(N, 3)
    for s in (1, 2, 3, 4):  # 4 evicts 1: the ring holds 4, 2, 3 in slots 0, 1, 2
        q = round_(q, [s], OPINION)
    assert [int(x) for x in np.asarray(q.ids)[0]] == [4, 2, 3]
    assert seen(q, 2) == ([3, 4], 2)
    assert seen(q, 3) == ([2, 3, 4], 3)
    assert seen(q, 5) == ([2, 3, 4], 3)  # keep beyond the entries: all of them
    assert sorted(seen(q)[0]) == [2, 3, 4]


def test_keep_with_fewer_entries_and_empty_queues():
    q = round_(messaging.empty(N, N - 1), [6], OPINION)
    assert seen(q, 2) == ([6], 1)
    assert np.asarray(messaging.view(q, 2)[0])[0].tolist() == [1, 0, 0, 0, 0, 0, 0]  # 6's opinion, then zeros
    assert seen(q, 2, robot=3) == ([], 0)  # robot 3 listened to nothing
    ops, quals, size = messaging.view(q, 2)
    assert np.all(np.asarray(ops)[0, 1:] == 0) and np.all(np.asarray(quals) == 0)
    assert np.asarray(size).tolist() == [1, 0, 0, 0, 0, 0, 0, 0]
    q = messaging.clear(q, jnp.ones(N, bool))  # a decision empties the list
    assert seen(q, 2) == ([], 0)


def test_keep_carries_the_qualities_of_the_kept_entries():
    quality = jnp.asarray(np.arange(N) / 10.0, jnp.float32)
    sender, lis = np.zeros(N, bool), np.zeros(N, bool)
    sender[[1, 2, 5]] = True
    lis[0] = True
    q = messaging.deliver(messaging.empty(N, N - 1), jnp.asarray(OPINION), jnp.asarray(sender), jnp.asarray(lis),
                          jnp.ones((N, N), bool), quality=quality)
    ops, quals, size = messaging.view(q, 2)
    assert np.asarray(ops)[0, :2].tolist() == [OPINION[2], OPINION[5]] == [0, 0]
    assert seen(q, 2) == ([2, 5], 2)
    np.testing.assert_allclose(np.asarray(quals)[0, :2], [0.2, 0.5], rtol=1e-6)


def test_keep_on_a_batch_of_swarms():
    """A batch axis last (the kernel's layout): each swarm's newest entries."""
    a = round_(round_(messaging.empty(N, N - 1), [1, 2, 3], OPINION), [4], OPINION)
    b = round_(messaging.empty(N, N - 1), [5, 6], OPINION)
    batch = messaging.Queue(*(jnp.stack([getattr(a, f), getattr(b, f)], axis=-1)
                              for f in ("ids", "ops", "quals", "count")))
    ids, _, size = messaging.view(batch.replace(ops=batch.ids), 2)
    assert np.asarray(size)[0].tolist() == [2, 2]
    assert np.asarray(ids)[0, :2, 0].tolist() == [3, 4]
    assert np.asarray(ids)[0, :2, 1].tolist() == [5, 6]
    ops, _, _ = messaging.view(batch, 2)
    assert np.asarray(ops)[0, :2, 0].tolist() == [OPINION[3], OPINION[4]]
    assert np.asarray(ops)[0, :2, 1].tolist() == [OPINION[5], OPINION[6]]


@pytest.mark.slow  # three kernels to compile; the digest test below runs by default
def test_the_decision_window_is_the_original_codes_list_as_a_preset_switch(monkeypatch):
    """`decision_window=2` with a queue for every sender, first heard kept: the runs of
    the decision's view replaced by `messaging.view(queue, keep=2)` (how the stored
    comparison with the original code was computed), bit for bit."""
    import jax

    from cdmjax import benchmark, mechanisms
    from cdmjax.config import get_preset
    list_model = "argos-code:queue_size=19"  # the argos presets keep the first-heard entry
    protocol = lambda p: benchmark.Protocol(settings=6, duration=60.0, preset=get_preset(p))  # noqa: E731
    cell = lambda p: benchmark.run_cell(mechanisms.get("vm"), 0.25, "White", protocol(p), batch_size=6)  # noqa: E731
    switched = cell(list_model + ",decision_window=2")
    view = messaging.view
    monkeypatch.setattr(messaging, "view", lambda queue, keep=None: view(queue, 2 if keep is None else keep))
    jax.clear_caches()
    patched = cell(list_model)
    monkeypatch.setattr(messaging, "view", view)
    jax.clear_caches()
    whole = cell(list_model)
    for f in ("consensus_time", "exit"):
        np.testing.assert_array_equal(np.asarray(switched[f]), np.asarray(patched[f]), err_msg=f)
    assert not np.array_equal(np.asarray(switched["consensus_time"]), np.asarray(whole["consensus_time"]),
                              equal_nan=True)  # the window changes the runs


def test_a_field_added_to_the_model_keeps_the_stored_caches_names():
    """decision_window at its default is left out of the digest (the population's pieces
    are stored under paper-eebf8838_...), and a record without it is the whole-queue model."""
    from pathlib import Path

    from cdmjax.config import SimConfig, get_preset, model_digest, model_record, same_model
    assert model_digest(get_preset("paper")) == "eebf8838"
    raw = Path(__file__).resolve().parents[1] / "docs" / "results" / "population" / "raw"
    assert any(p.name.startswith("paper-eebf8838_") for p in raw.iterdir())
    windowed = get_preset("paper:decision_window=2")
    assert model_digest(windowed) != "eebf8838"
    old_record = {k: v for k, v in model_record(get_preset("paper")).items() if k != "decision_window"}
    assert same_model(old_record, get_preset("paper")) and not same_model(old_record, windowed)
    with pytest.raises(ValueError, match="decision_window"):
        SimConfig(decision_window=5)  # beyond the queue's 4 slots
