"""The proximity rays' neighbour lists: exact lists, the same hits, the same runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.config import get_preset, model_record, override, resized, same_model
from cdmjax.swarm import arena, devices, motion, neighbours, sensors, simulator
from cdmjax.swarm.simulator import simulate, trajectory
from cdmjax.swarm.spatial import GRID_FROM, Spatial

RESULT_FIELDS = ("consensus_time", "consensus_opinion", "correct_time", "exit", "final_correct_fraction", "steps")


def _positions(n, batch, size, seed=0):
    return jax.random.uniform(jax.random.PRNGKey(seed), (n, 2, batch), minval=0.05, maxval=size - 0.05)


def test_lists_hold_the_first_robots_within_the_radius_in_index_order():
    pos = _positions(12, 3, 0.8)
    radius = 0.3
    d2 = np.asarray(sensors.pairwise_sq_distance(pos))
    for slots in (11, 3):
        near = neighbours.build(pos, radius, slots)
        idx, valid = np.asarray(near.idx), np.asarray(near.valid)
        for b in range(3):
            for i in range(12):
                close = [j for j in range(12) if j != i and d2[i, j, b] <= radius * radius]
                assert list(idx[i, valid[i, :, b], b]) == close[:slots]
                assert np.all(idx[i, ~valid[i, :, b], b] == i)  # unused slots hold the robot itself
            assert bool(near.overflow[b]) == any(
                sum(d2[i, j, b] <= radius * radius for j in range(12) if j != i) > slots for i in range(12))
    assert np.any(np.asarray(neighbours.build(pos, radius, 3).overflow))  # the small lists do overflow here


def _row_overflow(pos, radius, size, max_cells, capacity, member=None):
    """(*batch) bool, counted here: some robot's three rows of three cells hold more than
    `capacity` robots (of the members, all if None), or the cells are narrower than the radius."""
    cells = int(min(max_cells, max(1, np.floor(size / radius))))
    p = np.asarray(pos).reshape(pos.shape[0], 2, -1)
    inside = np.ones(p[:, 0].shape, bool) if member is None else np.asarray(member).reshape(p[:, 0].shape)
    out = []
    for k in range(p.shape[2]):
        c = np.clip(np.floor(p[:, :, k] / (size / cells)), 0, cells - 1).astype(int)
        worst = 0
        for cx, cy in c:
            for dx in (-1, 0, 1):
                if 0 <= cx + dx < cells:
                    worst = max(worst, int(np.sum((c[:, 0] == cx + dx) & (np.abs(c[:, 1] - cy) <= 1) & inside[:, k])))
        out.append(worst > capacity or size / cells < radius)
    return np.array(out).reshape(pos.shape[2:])


@pytest.mark.parametrize("n,size,slots,max_cells,capacity", [
    (12, 0.8, 11, 2, 12), (12, 0.8, 3, 2, 12),  # one list overflows
    (200, 6.0, 8, 20, 12), (200, 6.0, 8, 20, 4),  # rows of 4 overflow
    (50, 2.0, 6, 8, 12), (30, 2.0, 6, 3, 30)])  # cells of 2.0 / 6 m (6 fit the radius), or 3 capped
def test_lists_from_a_cell_list_are_the_all_pairs_lists_or_say_they_overflow(n, size, slots, max_cells, capacity):
    radius = 0.3
    pos = _positions(n, 6, size, seed=n + max_cells + capacity)
    pos = pos.reshape(n, 2, 2, 3)  # two batch axes
    # compiled, as in the kernel (op by op, every operation compiles on its own)
    a = jax.jit(neighbours.build, static_argnums=2)(pos, radius, slots)
    g = jax.jit(neighbours.build_grid, static_argnums=(2, 4, 5))(pos, radius, slots, size, max_cells, capacity)
    ok = ~np.asarray(g.overflow)
    for f in ("idx", "valid"):
        np.testing.assert_array_equal(np.asarray(getattr(g, f))[..., ok], np.asarray(getattr(a, f))[..., ok])
    np.testing.assert_array_equal(np.asarray(g.overflow),
                                  np.asarray(a.overflow) | _row_overflow(pos, radius, size, max_cells, capacity))


def test_a_cell_list_finds_every_member_within_the_radius_once_or_says_it_overflowed():
    n, size, radius = 60, 2.4, 0.5
    pos = _positions(n, 6, size, seed=11)
    member = jax.random.uniform(jax.random.PRNGKey(12), (n, 6)) < 0.5
    d2 = np.asarray(sensors.pairwise_sq_distance(pos))
    m = np.asarray(member)
    for capacity in (24, 5):
        found, overflow = (np.asarray(x) for x in jax.jit(neighbours.within, static_argnums=(3, 4))(
            pos, radius, size, 8, capacity, member))
        np.testing.assert_array_equal(overflow, _row_overflow(pos, radius, size, 8, capacity, member))
        for b in np.flatnonzero(~overflow):
            for i in range(n):
                close = sorted(j for j in range(n) if j != i and m[j, b] and d2[i, j, b] <= radius * radius)
                assert sorted(found[i, found[i, :, b] < n, b]) == close  # each once, the others n
        assert overflow.any() if capacity == 5 else not overflow.any()


def test_rays_against_fresh_lists_see_the_same_hits_as_against_all_robots():
    params = get_preset("paper").params
    reach = float(params.ray_range + params.robot_radius)
    skin = 0.1
    pos = _positions(40, 8, 1.0, seed=1)  # dense: many robots within reach
    heading = jax.random.uniform(jax.random.PRNGKey(2), (40, 8), maxval=2 * np.pi)
    near = jax.jit(neighbours.build, static_argnums=2)(pos, reach + skin, 39)
    # every robot moved by up to skin / 2 since the lists were built: still fresh
    step = jax.random.uniform(jax.random.PRNGKey(3), (40, 2, 8), minval=-1, maxval=1) * (0.5 * skin / np.sqrt(2))
    rays = jax.jit(lambda p, near: (sensors.proximity(p, heading, params), sensors.proximity(p, heading, params, near=near)))
    for p in (pos, pos + step):
        assert bool(neighbours.fresh(near, p, 0.5 * skin))
        every, listed = rays(p, near)
        d_all, det_all, near_all = (np.asarray(x) for x in every)
        d_list, det_list, near_list = (np.asarray(x) for x in listed)
        in_range = d_all <= float(params.ray_range)
        assert in_range.any() and det_all.any() and (~det_all).any()
        np.testing.assert_array_equal(d_list[in_range], d_all[in_range])
        assert np.all(d_list[~in_range] > float(params.ray_range))
        np.testing.assert_array_equal(det_list, det_all)
        np.testing.assert_array_equal(near_list[det_all], near_all[det_all])
    assert not bool(neighbours.fresh(near, pos + step * 3, 0.5 * skin))


def test_contacts_against_the_lists_push_exactly_as_against_all_robots():
    params = get_preset("argos").params
    pos = _positions(40, 8, 0.6, seed=8)  # crowded: many overlapping pairs
    near = neighbours.build(pos, float(params.ray_range + params.robot_radius) + 0.1, 39)
    d2 = np.asarray(sensors.pairwise_sq_distance(pos))
    assert np.sum((d2 < (2 * float(params.robot_radius)) ** 2).sum(1) > 2) > 10  # robots with 2+ overlaps
    np.testing.assert_array_equal(np.asarray(motion.resolve_contacts(pos, params, near)),
                                  np.asarray(motion.resolve_contacts(pos, params)))


@pytest.mark.parametrize("preset,robots,mech,grid", [
    ("paper", 20, "vm", {}),  # the default capacities: hardly a poll or round overflows
    # small lists and rows: many polls, contact passes and rounds overflow, and those runs run again
    ("argos-code", 20, "hc2", dict(slots=2, capacity=3, comm_capacity=3)),
    pytest.param("paper", 20, "vm", dict(slots=2, capacity=2, comm_capacity=2), marks=pytest.mark.slow),
    # where `auto` switches to the grid (GRID_FROM) and the large-swarm results were computed
    pytest.param("paper", 150, "hc2", {}, marks=pytest.mark.heavy),
    pytest.param("paper", 50, "hc2", {}, marks=pytest.mark.slow),  # a grown arena
    pytest.param("argos", 50, "vm", {}, marks=pytest.mark.slow),  # the contact solver, one pass
    pytest.param("paper", 50, "dc", {}, marks=pytest.mark.slow),  # qualities travel
])
def test_runs_with_the_grid_equal_all_pairs_runs_bit_for_bit(preset, robots, mech, grid):
    """The all-pairs runs under the plain forms (the same bits as the CPU's, which the
    fingerprints check; at 150 robots they compile in a third of the time)."""
    p = resized(get_preset(preset), robots)
    settings = arena.make_settings(jax.random.PRNGKey(4), 12, 0.52, p.config, p.params)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(5), i))(jnp.arange(12))
    m = mechanisms.get(mech)
    a = simulate(m, settings, keys, p.config, p.params, 60.0,
                 execution=devices.Execution(policy="plain", spatial=Spatial("all_pairs")))
    b = simulate(m, settings, keys, p.config, p.params, 60.0, execution=devices.Execution(spatial=Spatial("grid", **grid)))
    for f in RESULT_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(b, f)), np.asarray(getattr(a, f)), err_msg=f)
    assert not np.any(np.asarray(a.neighbour_overflows))
    overflows = np.asarray(b.neighbour_overflows)
    assert overflows.any() if grid else overflows.sum() <= 12  # the small ones overflow, the default hardly


@pytest.mark.slow  # every step's state at 50 robots; the default run compares whole runs (above)
def test_a_trajectory_with_the_grid_is_the_all_pairs_trajectory():
    p = resized(get_preset("paper"), 50)
    setting = jax.tree_util.tree_map(lambda x: x[0], arena.make_settings(jax.random.PRNGKey(6), 1, 0.52,
                                                                         p.config, p.params))
    m = mechanisms.get("hc2")
    ta, ra = trajectory(m, setting, jax.random.PRNGKey(7), p.config, p.params, 40.0,
                        execution=devices.Execution(spatial=Spatial("all_pairs")))
    tb, rb = trajectory(m, setting, jax.random.PRNGKey(7), p.config, p.params, 40.0,
                        execution=devices.Execution(spatial=Spatial("grid")))
    for f in ("position", "heading", "opinion", "decided"):
        np.testing.assert_array_equal(np.asarray(getattr(tb, f)), np.asarray(getattr(ta, f)), err_msg=f)


def test_runs_that_overflow_run_again_with_larger_capacities_and_keep_their_first_counts():
    """`with_larger_capacities` on a worked case: runs 1 and 3 of 4 overflowed; they (and
    only they) run again with the doubled setting, whose run 3 overflows once more and
    runs again at the next; the counts stay the first attempt's."""
    n = 200
    first = Spatial("grid", slots=2, skin=0.1, capacity=3, comm_capacity=5)
    calls = []

    def result(values, counts):
        v = jnp.asarray(values, jnp.float32)
        return simulator.RunResult(v, v, v > 0, v, v > 0, v, v, jnp.asarray(counts, jnp.int32),
                                   jnp.asarray(counts, jnp.int32))

    def again(spatial, idx):
        calls.append((spatial, None if idx is None else list(idx)))
        if spatial == first.larger(n):  # the two runs again: run 3 (the second) overflows again
            return simulator.with_larger_capacities(result([10.0, 30.0], [0, 2]), spatial, n, again)
        return result([33.0], [0])

    out = simulator.with_larger_capacities(result([0.0, 1.0, 2.0, 3.0], [0, 4, 0, 1]), first, n, again)
    assert calls == [(first.larger(n), [1, 3]), (first.larger(n).larger(n), [1])]
    assert first.larger(n) == Spatial("grid", slots=4, skin=0.1, capacity=6, comm_capacity=10)
    np.testing.assert_array_equal(np.asarray(out.consensus_time), [0.0, 10.0, 2.0, 33.0])
    np.testing.assert_array_equal(np.asarray(out.neighbour_overflows), [0, 4, 0, 1])
    # with early stop by blocks, every run again (one run's first attempt moved its block's stop)
    calls.clear()
    whole = simulator.with_larger_capacities(result([0.0, 1.0], [0, 4]), first, n,
                                             lambda sp, idx: calls.append(idx) or result([5.0, 6.0], [0, 0]), True)
    assert calls == [None] and np.asarray(whole.consensus_time).tolist() == [5.0, 6.0]
    np.testing.assert_array_equal(np.asarray(whole.neighbour_overflows), [0, 4])
    # all pairs at last (a row could hold the swarm, or past MAX_CAPACITY), never for a swarm without lists
    assert Spatial("grid", capacity=n).larger(n).method == "all_pairs"
    assert Spatial("grid").larger(1000) == Spatial("grid", slots=16, capacity=32, comm_capacity=64)
    assert Spatial("grid").larger(1000).larger(1000).method == "all_pairs"  # past MAX_CAPACITY
    assert Spatial("grid").larger(150).method == "all_pairs"  # 3 x 64 candidates hold the swarm
    untouched = result([1.0], [3])
    assert simulator.with_larger_capacities(untouched, Spatial("all_pairs"), n, None) is untouched


@pytest.mark.slow  # kernels of its own: the worked case above checks the logic in the default run
def test_overflowing_runs_inside_a_jit_are_all_pairs_runs():
    """Traced (a fitness kernel's case: no host round trip), a batch where a run overflows
    is run again by all pairs: the outcomes of all pairs."""
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(4), 8, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(5), 8)
    m = mechanisms.get("vm")
    tiny = devices.Execution(spatial=Spatial("grid", slots=1, capacity=1, comm_capacity=1))
    traced = jax.jit(lambda s, k: simulate(m, s, k, p.config, p.params, 20.0, execution=tiny))(settings, keys)
    plain = simulate(m, settings, keys, p.config, p.params, 20.0, execution=devices.Execution(spatial=Spatial("all_pairs")))
    for f in RESULT_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(traced, f)), np.asarray(getattr(plain, f)), err_msg=f)
    assert np.asarray(traced.neighbour_overflows).all()
    # the first attempt alone (lists of one slot) is not all pairs' run: the run again matters
    ex = tiny.resolved()
    padded, _ = simulator.batch_layout(8, ex)
    first = simulator._simulate(m, p.config, False, 200, ex, False,
                                *devices.pad_to((settings, keys, (None, None)), 8, padded), p.params,
                                (jnp.int32(400), jnp.int32(0)))
    assert not np.array_equal(np.asarray(first.final_correct_fraction)[:8], np.asarray(plain.final_correct_fraction))


@pytest.mark.slow  # kernels of its own: the worked case above checks the logic in the default run
def test_with_early_stop_by_blocks_an_overflow_reruns_the_whole_call(monkeypatch):
    """A block's early stop waits for its slowest run, so a run's first attempt could move
    the others' steps: `simulate` asks for the whole call again then, and only then (not
    without early stop, not with compaction); the whole call again is all pairs' call,
    every field (lists and rows of 4 overflow in every run here)."""
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(6), 16, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(7), 16)
    m = mechanisms.get("hc2")
    small = devices.Execution(block_size=8, spatial=Spatial("grid", slots=4, capacity=4, comm_capacity=4))
    asked, rerun = [], simulator.with_larger_capacities
    monkeypatch.setattr(simulator, "with_larger_capacities",
                        lambda r, sp, n, again, whole=False: asked.append(whole) or rerun(r, sp, n, again, whole))
    got = simulate(m, settings, keys, p.config, p.params, 100.0, early_stop=True, chunk_steps=100, execution=small)
    assert asked[0] is True
    asked.clear()
    two = jax.tree_util.tree_map(lambda x: x[:2], settings), keys[:2]
    simulate(m, *two, p.config, p.params, 10.0, execution=devices.Execution(block_size=8, spatial=Spatial("grid")))
    simulate(m, *two, p.config, p.params, 10.0, early_stop=True,
             execution=devices.Execution(block_size=8, spatial=Spatial("grid"), compact=True))
    assert asked == [False, False]  # without early stop, or by compaction: each run alone
    want = simulate(m, settings, keys, p.config, p.params, 100.0, early_stop=True, chunk_steps=100,
                    execution=devices.Execution(block_size=8, spatial=Spatial("all_pairs")))
    for f in RESULT_FIELDS + ("late_correct_fraction",):
        np.testing.assert_array_equal(np.asarray(getattr(got, f)), np.asarray(getattr(want, f)), err_msg=f)
    assert np.asarray(got.neighbour_overflows).all()


def test_lists_gone_stale_for_the_contacts_flag_their_run():
    """The contact solver's query says, per run, where a robot moved beyond what the lists
    hold for the contact distance (or the margin is negative): the step counts it as an
    overflow of that run."""
    from cdmjax.swarm.spatial import CellList

    params = get_preset("argos").params
    pos = _positions(20, 3, 2.0, seed=3)
    search = CellList(Spatial("grid"), 20)
    near = search.initial_lists(pos, params)
    margin = 0.5 * (float(neighbours.radius(params, 0.1)) - 2 * float(params.robot_radius))
    _, stale = search.contact_lists(near, pos, params)
    assert not np.asarray(stale).any()
    moved = pos.at[4, 0, 1].add(1.01 * margin)  # one robot of run 1 beyond the margin
    _, stale = search.contact_lists(near, moved, params)
    assert np.asarray(stale).tolist() == [False, True, False]
    _, stale = search.contact_lists(near, pos, params.replace(ray_range=0.0, robot_radius=0.2))  # margin < 0
    assert np.asarray(stale).all()


def test_the_grid_is_the_default_from_grid_from_robots_on():
    assert not Spatial().grid(GRID_FROM - 2) and Spatial().grid(GRID_FROM)
    assert Spatial("grid").grid(20) and not Spatial("all_pairs").grid(1000)


def test_bad_neighbour_settings_are_refused():
    with pytest.raises(ValueError, match="neighbour search must be one of"):
        Spatial("cells")
    for name in ("slots", "capacity", "comm_capacity"):
        with pytest.raises(ValueError, match=f"{name} must be an int >= 1"):
            Spatial(**{name: 0})
    with pytest.raises(ValueError, match="slots"):
        Spatial(slots=2.5)
    with pytest.raises(ValueError, match="skin"):
        Spatial(skin=0.0)
    with pytest.raises(TypeError, match="spatial must be a Spatial"):
        devices.Execution(spatial="grid")


def test_neighbour_search_is_not_part_of_the_model():
    p = get_preset("paper")
    with pytest.raises(ValueError, match="computation setting"):
        override(p, neighbours="grid")
    # records written while the fields were in the record still describe the model
    assert same_model(dict(model_record(p), neighbour_slots=0, neighbour_skin=0.1, neighbour_cells=0, comm_slots=32), p)
    assert same_model(dict(model_record(p), neighbours="grid", neighbour_capacity=4, comm_capacity=9), p)
    assert not same_model(dict(model_record(p), comm_range=0.5), p)
