import jax
import numpy as np
import pytest

from cdmjax.swarm import arena
from cdmjax.config import SimConfig


@pytest.mark.parametrize("rho,count", [(0.25, 80), (0.52, 137), (0.67, 160), (0.82, 180), (1.0, 200)])
def test_exact_minority_tile_counts(preset, rho, count):
    assert arena.minority_tiles(rho) == count
    s = arena.make_settings(jax.random.PRNGKey(3), 8, rho, preset.config, preset.params, "White")
    black = np.sum(~np.asarray(s.pattern), axis=(1, 2))
    assert np.all(black == count)
    # the realised difficulty is the requested one, up to rounding of the tile count
    realised = black / (400 - black)
    assert np.all(np.abs(realised - rho) < 0.01)


def test_black_is_exact_mirror_of_white(preset):
    key = jax.random.PRNGKey(7)
    w = arena.make_settings(key, 5, 0.52, preset.config, preset.params, "White")
    b = arena.make_settings(key, 5, 0.52, preset.config, preset.params, "Black")
    assert np.array_equal(np.asarray(b.pattern), ~np.asarray(w.pattern))
    assert np.array_equal(np.asarray(b.opinion), 1 - np.asarray(w.opinion))
    assert np.array_equal(np.asarray(b.position), np.asarray(w.position))
    assert np.array_equal(np.asarray(b.heading), np.asarray(w.heading))
    assert np.all(np.asarray(w.dominant) == 1) and np.all(np.asarray(b.dominant) == 0)
    # the correct side starts with the same robots
    assert np.array_equal(np.asarray(w.opinion) == 1, np.asarray(b.opinion) == 0)


def test_poses_inside_non_overlapping_and_half_split(preset):
    s = arena.make_settings(jax.random.PRNGKey(11), 50, 0.25, preset.config, preset.params)
    pos = np.asarray(s.position)
    r, size = preset.params.robot_radius, preset.params.arena_size
    assert np.all(pos >= r) and np.all(pos <= size - r)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) + np.eye(20) * 10
    assert d.min() >= 2 * r - 1e-6
    assert np.all(np.asarray(s.opinion).sum(axis=1) == 10)


def test_settings_depend_only_on_key_and_index(preset):
    key = jax.random.PRNGKey(5)
    a = arena.make_settings(key, 4, 0.25, preset.config, preset.params)
    b = arena.make_settings(key, 9, 0.25, preset.config, preset.params)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y)[:4])


def test_one_draw_kernel_serves_every_model_option_of_a_swarm_size(preset):
    """A setting reads only the robot and tile counts of the configuration: other presets'
    and options' configurations draw the same settings with the same compiled kernel."""
    from cdmjax.config import get_preset, override
    key = jax.random.PRNGKey(6)
    a = arena.make_settings(key, 3, 0.52, preset.config, preset.params)
    compiled = arena._make_chunk._cache_size()
    others = [override(preset, vector_avoidance=True, walk_timers_twice=True).config, get_preset("argos").config]
    assert len({preset.config, *others}) == 3  # three static configurations
    for config in others:
        b = arena.make_settings(key, 3, 0.52, config, preset.params)
        for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
            assert np.array_equal(np.asarray(x), np.asarray(y))
    assert arena._make_chunk._cache_size() == compiled
    assert arena.draw_config(get_preset("argos").config) == arena.draw_config(preset.config)


@pytest.mark.parametrize("rho", [0.0, -0.1, 1.5, float("nan")])
def test_bad_difficulty_is_rejected(preset, rho):
    with pytest.raises(ValueError, match="difficulty"):
        arena.make_settings(jax.random.PRNGKey(0), 2, rho, preset.config, preset.params)


def test_odd_robot_count_is_rejected(preset):
    with pytest.raises(ValueError, match="even"):
        arena.make_settings(jax.random.PRNGKey(0), 2, 0.25, SimConfig(n_robots=21), preset.params)


def test_bad_dominant_is_rejected(preset):
    with pytest.raises(ValueError, match="dominant"):
        arena.make_settings(jax.random.PRNGKey(0), 2, 0.25, preset.config, preset.params, "Grey")


def test_clustered_floors_keep_the_exact_tile_count_and_cluster_more_with_scale():
    from cdmjax.config import ModelParams, SimConfig
    c, p = SimConfig(), ModelParams()
    key = jax.random.PRNGKey(3)
    uniform = arena.make_settings(key, 40, 0.52, c, p)
    index = {}
    for scale in (0.0, 1.0, 3.0):
        s = arena.make_settings(key, 40, 0.52, c, p, cluster_scale=scale)
        pats = np.asarray(s.pattern)
        assert ((~pats).sum(axis=(1, 2)) == arena.minority_tiles(0.52)).all()  # rho* exact
        index[scale] = np.mean([arena.same_colour_neighbours(x) for x in pats])
        np.testing.assert_array_equal(np.asarray(s.position), np.asarray(uniform.position))  # same poses
        black = arena.make_settings(key, 40, 0.52, c, p, dominant="Black", cluster_scale=scale)
        np.testing.assert_array_equal(np.asarray(black.pattern), ~pats)  # the exact mirror
    q = arena.minority_tiles(0.52) / 400
    assert abs(index[0.0] - (1 - 2 * q * (1 - q))) < 0.01  # uniform tiles: independent neighbours
    assert index[0.0] < index[1.0] - 0.15 < index[3.0] - 0.25
    with pytest.raises(ValueError, match="cluster_scale"):
        arena.make_settings(key, 2, 0.52, c, p, cluster_scale=-1.0)


def test_same_colour_neighbours_on_hand_made_patterns():
    halves = np.zeros((4, 4), bool)
    halves[2:] = True  # two solid halves: 24 pairs, 4 of them across the border
    assert arena.same_colour_neighbours(halves) == 20 / 24
    chess = (np.add.outer(np.arange(4), np.arange(4)) % 2).astype(bool)
    assert arena.same_colour_neighbours(chess) == 0.0
