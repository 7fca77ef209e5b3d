"""The proximity rays' neighbour lists: exact lists, the same hits, the same runs."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.config import SimConfig, get_preset, model_digest, model_record, override, resized, same_model
from cdmjax.swarm import arena, motion, neighbours, sensors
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


@pytest.mark.parametrize("n,size,slots,cells,capacity", [
    (12, 0.8, 11, 2, 12), (12, 0.8, 3, 2, 12),  # one list overflows
    (200, 6.0, 8, 20, 6), (200, 6.0, 8, 20, 2),  # cells of 2 overflow
    (50, 2.0, 6, 8, 4), (30, 2.0, 6, 9, 8)])  # cells of 2.0 / 9 m, narrower than the radius
def test_lists_from_a_cell_list_are_the_all_pairs_lists_or_say_they_overflow(n, size, slots, cells, capacity):
    radius = 0.3 if cells != 9 else 0.25
    pos = _positions(n, 6, size, seed=n + cells + capacity)
    pos = pos.reshape(n, 2, 2, 3)  # two batch axes
    a, g = neighbours.build(pos, radius, slots), neighbours.build_grid(pos, radius, slots, size, cells, capacity)
    ok = ~np.asarray(g.overflow)
    for f in ("idx", "valid"):
        np.testing.assert_array_equal(np.asarray(getattr(g, f))[..., ok], np.asarray(getattr(a, f))[..., ok])
    assert np.all(np.asarray(g.overflow) >= np.asarray(a.overflow))  # a list that overflows says so either way
    counts = np.stack([np.histogram2d(np.asarray(pos[:, 0, i, j]), np.asarray(pos[:, 1, i, j]), bins=cells,
                                      range=[[0, size], [0, size]])[0].max() for i in range(2) for j in range(3)])
    cell_overflow = (counts > capacity).reshape(2, 3) | (size / cells < radius)
    np.testing.assert_array_equal(np.asarray(g.overflow), np.asarray(a.overflow) | cell_overflow)


def test_rays_against_fresh_lists_see_the_same_hits_as_against_all_robots():
    params = get_preset("paper").params
    reach = float(params.ray_range + params.robot_radius)
    skin = 0.1
    pos = _positions(40, 8, 1.0, seed=1)  # dense: many robots within reach
    heading = jax.random.uniform(jax.random.PRNGKey(2), (40, 8), maxval=2 * np.pi)
    near = neighbours.build(pos, reach + skin, 39)
    # every robot moved by up to skin / 2 since the lists were built: still fresh
    step = jax.random.uniform(jax.random.PRNGKey(3), (40, 2, 8), minval=-1, maxval=1) * (0.5 * skin / np.sqrt(2))
    for p in (pos, pos + step):
        assert bool(neighbours.fresh(near, p, 0.5 * skin))
        d_all, det_all, near_all = (np.asarray(x) for x in sensors.proximity(p, heading, params))
        d_list, det_list, near_list = (np.asarray(x) for x in sensors.proximity(p, heading, params, near=near))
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


def _broadcast_lists(slots, capacity):
    return lambda p: dict(comm_slots=slots, comm_cells=max(1, int(float(p.params.arena_size) / 0.75)),
                          comm_cell_capacity=capacity)


@pytest.mark.parametrize("preset,robots,mech,lists", [
    # the rays' and the contact solver's lists
    # lists of 3 overflow on about a quarter of the polls: both paths (-m slow: the case below
    # runs the same lists, built from a cell list)
    pytest.param("paper", 20, "vm", dict(neighbour_slots=3), marks=pytest.mark.slow),
    ("argos-code", 20, "hc2", dict(neighbour_slots=8)),  # vector avoidance and the contact solver (4 passes)
    ("paper", 20, "vm", dict(neighbour_slots=3, neighbour_cells=6, neighbour_cell_capacity=3)),  # from a cell list
    pytest.param("argos-code", 20, "hc2", dict(neighbour_slots=8, neighbour_cells=5, neighbour_cell_capacity=3),
                 marks=pytest.mark.slow),
    pytest.param("paper", 50, "hc2", dict(neighbour_slots=8), marks=pytest.mark.slow),  # a grown arena
    pytest.param("argos", 50, "vm", dict(neighbour_slots=8), marks=pytest.mark.slow),  # the contact solver, one pass
    # the broadcast's lists within 0.7 m, from cells of at least 0.75 m
    # lists of 16 in a 2 m arena: hardly a round overflows (-m slow: the case below runs both paths)
    pytest.param("paper", 20, "hc2", _broadcast_lists(16, 12), marks=pytest.mark.slow),
    ("paper", 20, "vm", _broadcast_lists(10, 8)),  # lists of 10: some swarms overflow at the start, all pairs then
    pytest.param("paper", 50, "dc", _broadcast_lists(16, 12), marks=pytest.mark.slow),  # qualities travel
])
def test_runs_with_lists_equal_all_pairs_runs_bit_for_bit(preset, robots, mech, lists):
    p = resized(get_preset(preset), robots)
    settings = arena.make_settings(jax.random.PRNGKey(4), 12, 0.52, p.config, p.params)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(5), i))(jnp.arange(12))
    m = mechanisms.get(mech)
    a = simulate(m, settings, keys, p.config, p.params, 60.0)
    changes = lists(p) if callable(lists) else lists
    b = simulate(m, settings, keys, override(p, **changes).config, p.params, 60.0)
    for f in RESULT_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(b, f)), np.asarray(getattr(a, f)), err_msg=f)


@pytest.mark.slow  # every step's state at 50 robots; the default run compares whole runs (above)
def test_a_trajectory_with_lists_is_the_all_pairs_trajectory():
    p = resized(get_preset("paper"), 50)
    setting = jax.tree_util.tree_map(lambda x: x[0], arena.make_settings(jax.random.PRNGKey(6), 1, 0.52,
                                                                         p.config, p.params))
    m = mechanisms.get("hc2")
    ta, ra = trajectory(m, setting, jax.random.PRNGKey(7), p.config, p.params, 40.0)
    tb, rb = trajectory(m, setting, jax.random.PRNGKey(7), override(p, neighbour_slots=6).config, p.params, 40.0)
    for f in ("position", "heading", "opinion", "decided"):
        np.testing.assert_array_equal(np.asarray(getattr(tb, f)), np.asarray(getattr(ta, f)), err_msg=f)


def test_bad_neighbour_settings_are_refused():
    with pytest.raises(ValueError, match="neighbour_slots"):
        SimConfig(neighbour_slots=-1)
    with pytest.raises(ValueError, match="neighbour_slots"):
        SimConfig(neighbour_slots=2.5)
    with pytest.raises(ValueError, match="neighbour_skin"):
        SimConfig(neighbour_slots=4, neighbour_skin=0.0)
    with pytest.raises(ValueError, match="needs neighbour_slots"):
        SimConfig(neighbour_cells=4)
    with pytest.raises(ValueError, match="neighbour_cell_capacity"):
        SimConfig(neighbour_slots=4, neighbour_cells=4, neighbour_cell_capacity=0)
    with pytest.raises(ValueError, match="go together"):
        SimConfig(comm_slots=8)
    with pytest.raises(ValueError, match="comm_slots must be"):
        SimConfig(comm_slots=-1, comm_cells=2)


def test_neighbour_lists_are_not_part_of_the_model():
    p = get_preset("paper")
    q = override(p, neighbour_slots=8, neighbour_skin=0.2, neighbour_cells=6, neighbour_cell_capacity=4,
                 comm_slots=8, comm_cells=2, comm_cell_capacity=9)
    assert model_record(q) == model_record(p) and model_digest(q) == model_digest(p)
    # records written while the fields were in the record still describe the model
    assert same_model(dict(model_record(p), neighbour_slots=0, neighbour_skin=0.1), p)
    assert not same_model(dict(model_record(p), comm_range=0.5), p)
