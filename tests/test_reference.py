"""The JAX kernel against the plain NumPy reference of the model (cdmjax/reference.py)."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from cdmjax import mechanisms, reference
from cdmjax.swarm import arena, simulator
from cdmjax.config import get_preset, override
from conftest import flat_state

CONTINUOUS = ("position", "heading", "straight_left", "rotate_left", "target", "zeta", "phase_left", "quality",
              "queue_quals")


def as_dict(state):
    flat = flat_state(state)
    assert set(flat) == set(reference.FIELDS)
    return {f: np.asarray(flat[f]) for f in reference.FIELDS}


OPTIONS = dict(broadcast_while_receiving=False, avoid_from_heading=True, refresh_known_sender=False,
               walk_timers_twice=True, vector_avoidance=True)
PAPER_OPTIONS = {k: v for k, v in OPTIONS.items() if k != "vector_avoidance"}  # it replaces the paper's avoidance


@pytest.mark.parametrize("preset_name,rule,options", [("paper", "hc2", {}), ("argos", "mr", {}),
                                                      ("paper", "mr", PAPER_OPTIONS), ("paper", "dc", {}),
                                                      pytest.param("argos", "dc", {}, marks=pytest.mark.slow),
                                                      ("argos", "hc2", dict(vector_avoidance=True, walk_timers_twice=True,
                                                                           contact_passes=4)),
                                                      ("paper", "vm", dict(vector_avoidance=True)),
                                                      ("beeground", "hc1", {})])
def test_each_step_matches_the_reference(preset_name, rule, options):
    p = get_preset(preset_name)
    # crowd the robots a little so that avoidance, unstuck and messages all happen
    p = override(p, arena_size=0.9 * p.params.arena_size, **options)
    c, prm = p.config, p.params
    s = arena.make_settings(jax.random.PRNGKey(4), 1, 0.25, c, prm)
    setting = jax.tree_util.tree_map(lambda x: x[0], s)
    state = simulator.reset(jax.random.PRNGKey(5), setting, c, prm)
    mech = mechanisms.get(rule)
    mech_keys = jax.random.split(jax.random.PRNGKey(0), c.n_robots)
    step = jax.jit(lambda st, t, um, ud: simulator.step_with_noise(
        st, t, setting, None, mech, c, prm, um, ud, mech_keys))
    u_rule = np.asarray(jax.vmap(jax.random.uniform)(mech_keys))  # the draw of VM's and DC's pick
    rng = np.random.default_rng(0)
    pattern = np.asarray(setting.pattern)
    mismatches, seen, adopted, pivots = 0, set(), 0, 0
    n_steps = 600
    for t in range(n_steps):
        um = rng.random(c.n_robots).astype(np.float32)
        ud = rng.random(c.n_robots).astype(np.float32)
        old = as_dict(state)
        ref = reference.step(old, t, pattern, reference.RULES[rule], um, ud, u_rule, c, prm,
                             reference.MODULATED.get(rule, True))
        state = step(state, jnp.int32(t), jnp.asarray(um), jnp.asarray(ud))
        new = as_dict(state)
        adopted += int(np.sum(new["opinion"] != old["opinion"]))
        seen.update(int(m) for m in new["motion"])
        pivots += int(np.sum(new["detected"])) if c.vector_avoidance else 0
        for f in reference.FIELDS:
            if f == "queue_quals" and not mech.uses_quality:  # the kernel sends no qualities then
                assert not new[f].any()
                continue
            if f in CONTINUOUS:
                np.testing.assert_allclose(new[f], ref[f], atol=2e-4, err_msg=f"{f} at step {t}")
            elif f == "nearest" and not c.vector_avoidance:  # the nearest ray, used only where detected:
                # the kernel traces the rays against the robots within reach (sensors.proximity's
                # within reach on a CPU), so where nothing is in range it may name another ray than all pairs
                held = new["detected"]
                mismatches += not np.array_equal(new[f][held].astype(ref[f].dtype), ref[f][held])
            elif not np.array_equal(new[f].astype(ref[f].dtype), ref[f]):
                mismatches += 1
    assert mismatches == 0
    if c.vector_avoidance:  # straight and rotation, both overridden by pivots
        assert seen == {0, 1} and pivots > 100
    else:
        assert seen >= {0, 1, 2}  # straight, rotation and avoidance were exercised
    assert int(np.asarray(state.queue.count).max()) > 0
    assert adopted > 0  # some decisions changed an opinion


@pytest.mark.slow
def test_outcome_distribution_matches_the_reference():
    p = get_preset("paper")
    c, prm = p.config, p.params
    n_ref, n_jax = 20, 300
    s = arena.make_settings(jax.random.PRNGKey(9), n_jax, 0.25, c, prm)
    keys = jax.random.split(jax.random.PRNGKey(10), n_jax)
    res = simulator.simulate(mechanisms.get("hc2"), s, keys, c, prm, 200.0, early_stop=True)
    t_jax = np.asarray(res.consensus_time)
    t_ref = []
    for i in range(n_ref):
        setting = {k: np.asarray(getattr(s, k))[i] for k in ("pattern", "position", "heading", "opinion", "dominant")}
        t_ref.append(reference.run(setting, reference.rule_hc2, 200.0, c, prm, seed=i)["consensus_time"])
    t_ref = np.array(t_ref)
    assert np.mean(np.isnan(t_ref)) < 0.1 and np.mean(np.isnan(t_jax)) < 0.1
    p_value = stats.mannwhitneyu(t_ref[~np.isnan(t_ref)], t_jax[~np.isnan(t_jax)]).pvalue
    assert p_value > 1e-3
    assert abs(np.nanmean(t_ref) - np.nanmean(t_jax)) < 0.2 * np.nanmean(t_jax)


@functools.lru_cache(maxsize=None)
def _history(options: tuple, n_steps=600):
    """MR's run in the NumPy reference (which the step check above holds equal to the
    kernel step by step), from the kernel's initial state of the step check's setting."""
    base = override(get_preset("paper"), arena_size=0.9 * get_preset("paper").params.arena_size)
    s = arena.make_settings(jax.random.PRNGKey(4), 1, 0.25, base.config, base.params)  # the options draw no setting
    setting = jax.tree_util.tree_map(lambda x: x[0], s)
    state = as_dict(jax.jit(simulator.reset, static_argnums=2)(jax.random.PRNGKey(5), setting, base.config, base.params))
    p = override(base, **dict(options))
    c, prm = p.config, p.params
    u_rule = np.asarray(jax.vmap(jax.random.uniform)(jax.random.split(jax.random.PRNGKey(0), c.n_robots)))
    rng = np.random.default_rng(0)
    pattern = np.asarray(setting.pattern)
    out = []
    for t in range(n_steps):
        um, ud = (rng.random(c.n_robots).astype(np.float32) for _ in range(2))
        state = reference.step(state, t, pattern, reference.rule_mr, um, ud, u_rule, c, prm)
        out.append(state)
    return out


@pytest.mark.parametrize("option", sorted(OPTIONS))
def test_each_option_is_exercised_by_the_reference_check(option):
    """The step check above covers the options only if each one changes the run it checks."""
    base, changed = _history(()), _history(((option, OPTIONS[option]),))
    if option == "refresh_known_sender":  # same senders in the same slots, newer opinions
        differs = [t for t, (a, b) in enumerate(zip(base, changed)) if np.array_equal(a["queue_ids"], b["queue_ids"])
                   and not np.array_equal(a["queue_ops"], b["queue_ops"])]
    elif option == "walk_timers_twice":
        differs = [t for t, (a, b) in enumerate(zip(base, changed)) if not np.allclose(a["straight_left"], b["straight_left"])]
    elif option == "vector_avoidance":
        differs = [t for t, (a, b) in enumerate(zip(base, changed)) if not np.allclose(a["heading"], b["heading"])]
    elif option == "avoid_from_heading":
        differs = [t for t, (a, b) in enumerate(zip(base, changed)) if not np.allclose(a["target"], b["target"])]
    else:
        differs = [t for t, (a, b) in enumerate(zip(base, changed)) if not np.array_equal(a["queue_ids"], b["queue_ids"])]
    assert differs, f"{option} never changed the checked run"
