"""The proximity rays' neighbour lists: exact lists, the same hits, the same runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.config import GRID_FROM, SimConfig, get_preset, model_digest, model_record, override, resized, same_model
from cdmjax.swarm import arena, devices, motion, neighbours, sensors
from cdmjax.swarm.simulator import simulate, trajectory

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


def test_all_pairs_by_rows_are_all_pairs_bit_for_bit():
    # compiled, as in the kernel (op by op, eagerly, XLA rounds some products apart)
    pos = _positions(30, 5, 0.7, seed=9)  # crowded: many hits and overlaps
    heading = jax.random.uniform(jax.random.PRNGKey(10), (30, 5), maxval=2 * np.pi)
    for preset in ("paper", "argos"):
        params = get_preset(preset).params
        rows = jax.jit(lambda p, h: sensors.proximity(p, h, params, by_rows=True))(pos, heading)
        pairs = jax.jit(lambda p, h: sensors.proximity(p, h, params))(pos, heading)
        for x, y in zip(rows, pairs):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        assert np.asarray(pairs[1]).mean() > 0.3
        np.testing.assert_array_equal(np.asarray(jax.jit(lambda p: motion.resolve_contacts(p, params, by_rows=True))(pos)),
                                      np.asarray(jax.jit(lambda p: motion.resolve_contacts(p, params))(pos)))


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
    # small lists and rows: many polls and rounds overflow, all pairs by rows then
    ("argos-code", 20, "hc2", dict(neighbour_slots=2, neighbour_capacity=3, comm_capacity=3)),
    pytest.param("paper", 20, "vm", dict(neighbour_slots=2, neighbour_capacity=2, comm_capacity=2),
                 marks=pytest.mark.slow),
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
    a = simulate(m, settings, keys, override(p, neighbours="all_pairs").config, p.params, 60.0,
                 execution=devices.Execution(policy="plain"))
    b = simulate(m, settings, keys, override(p, neighbours="grid", **grid).config, p.params, 60.0)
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
    ta, ra = trajectory(m, setting, jax.random.PRNGKey(7), override(p, neighbours="all_pairs").config, p.params, 40.0)
    tb, rb = trajectory(m, setting, jax.random.PRNGKey(7), override(p, neighbours="grid").config, p.params, 40.0)
    for f in ("position", "heading", "opinion", "decided"):
        np.testing.assert_array_equal(np.asarray(getattr(tb, f)), np.asarray(getattr(ta, f)), err_msg=f)


def test_the_grid_is_the_default_from_grid_from_robots_on():
    assert not SimConfig(n_robots=GRID_FROM - 2).grid and SimConfig(n_robots=GRID_FROM).grid
    assert SimConfig(neighbours="grid").grid and not SimConfig(n_robots=1000, neighbours="all_pairs").grid


def test_bad_neighbour_settings_are_refused():
    with pytest.raises(ValueError, match="neighbours must be one of"):
        SimConfig(neighbours="cells")
    for name in ("neighbour_slots", "neighbour_capacity", "comm_capacity"):
        with pytest.raises(ValueError, match=f"{name} must be an int >= 1"):
            SimConfig(**{name: 0})
    with pytest.raises(ValueError, match="neighbour_slots"):
        SimConfig(neighbour_slots=2.5)
    with pytest.raises(ValueError, match="neighbour_skin"):
        SimConfig(neighbour_skin=0.0)


def test_neighbour_search_is_not_part_of_the_model():
    p = get_preset("paper")
    q = override(p, neighbours="grid", neighbour_slots=4, neighbour_skin=0.2, neighbour_capacity=4, comm_capacity=9)
    assert model_record(q) == model_record(p) and model_digest(q) == model_digest(p)
    # records written while the fields were in the record still describe the model
    assert same_model(dict(model_record(p), neighbour_slots=0, neighbour_skin=0.1, neighbour_cells=0, comm_slots=32), p)
    assert not same_model(dict(model_record(p), comm_range=0.5), p)
