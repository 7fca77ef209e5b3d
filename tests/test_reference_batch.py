"""The vectorised NumPy reference (cdmjax/reference_batch.py): equal to the robot-by-robot
reference step by step, its own initial draws distributed as the kernel's, and whole runs
from its own draws against the kernel's."""

import jax
import numpy as np
import pytest
from scipy import stats

from cdmjax import mechanisms, reference
from cdmjax import reference_batch as rb
from cdmjax.config import get_preset, override
from cdmjax.swarm import arena, simulator


@pytest.mark.parametrize("rule,options", [("hc2", {}), ("dc", {}), ("vm", {}), ("hc1", {}),
                                          ("mr", dict(broadcast_while_receiving=False, avoid_from_heading=True,
                                                      refresh_known_sender=False, walk_timers_twice=True,
                                                      listen_during_exploration=False))])
def test_a_batched_step_equals_the_robot_by_robot_reference(rule, options):
    p = get_preset("paper")
    p = override(p, arena_size=0.9 * p.params.arena_size, **options)  # crowded: avoidance and messages happen
    c, prm = p.config, p.params
    rng = np.random.default_rng(3)
    setting = rb.draw_settings(rng, 3, 0.52, c, prm)
    s = rb.initial_state(setting, rng, c, prm)
    start, decided, detected = s["opinion"].copy(), 0, 0
    for t in range(300):
        um, ud, ur = (rng.random(s["opinion"].shape) for _ in range(3))
        new = rb.step(s, t, setting["pattern"], rule, um, ud, ur, c, prm)
        for b in range(3):
            ref = reference.step({k: v[b] for k, v in s.items()}, t, setting["pattern"][b], reference.RULES[rule],
                                 um[b], ud[b], ur[b], c, prm, reference.MODULATED.get(rule, True))
            for f in reference.FIELDS:
                got, want = np.asarray(new[f][b]), np.asarray(ref[f])
                if f == "nearest":  # read only where a robot detects something (rb.proximity)
                    held = np.asarray(new["detected"][b])
                    got, want = got[held], want[held]
                if got.dtype.kind == "f":
                    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9, err_msg=f"{f}, step {t}, run {b}")
                else:
                    np.testing.assert_array_equal(got.astype(want.dtype), want, err_msg=f"{f}, step {t}, run {b}")
        decided += int(np.sum(s["disseminating"] & ~new["disseminating"]))
        detected += int(np.sum(new["detected"]))
        s = new
    assert decided > 10 and detected > 100 and int(s["queue_count"].max()) > 0
    assert np.any(s["opinion"] != start)


def test_the_references_own_draws_are_distributed_as_the_kernels():
    """Floors, poses and opinions of 400 settings drawn by NumPy against 400 of
    arena.make_settings: exact counts where the model fixes them, two-sample
    Kolmogorov-Smirnov tests (p > 0.001) where it draws."""
    p = get_preset("paper")
    c, prm = p.config, p.params
    ours = rb.draw_settings(np.random.default_rng(0), 400, 0.52, c, prm)
    kern = {k: np.asarray(v) for k, v in vars(arena.make_settings(jax.random.PRNGKey(0), 400, 0.52, c, prm)).items()}
    minority = arena.minority_tiles(0.52, c.grid_tiles ** 2)
    for s in (ours, kern):
        assert np.all((~s["pattern"]).reshape(400, -1).sum(1) == minority)  # White dominant: Black the minority
        assert np.all(s["opinion"].sum(1) == c.n_robots // 2)
        d = np.linalg.norm(s["position"][:, :, None] - s["position"][:, None], axis=-1)
        d[:, np.arange(c.n_robots), np.arange(c.n_robots)] = np.inf
        assert d.min() >= 2 * prm.robot_radius - 1e-6
        assert s["position"].min() >= prm.robot_radius and s["position"].max() <= prm.arena_size - prm.robot_radius
    for name, a, b in (("x", ours["position"][..., 0], kern["position"][..., 0]),
                       ("y", ours["position"][..., 1], kern["position"][..., 1]),
                       ("heading", ours["heading"], kern["heading"]),
                       ("first robot's x", ours["position"][:, 0, 0], kern["position"][:, 0, 0]),
                       ("black tile rows", np.nonzero(~ours["pattern"])[1], np.nonzero(~kern["pattern"])[1]),
                       ("robot 0's opinion", ours["opinion"][:, 0], kern["opinion"][:, 0])):
        assert stats.ks_2samp(np.ravel(a), np.ravel(b)).pvalue > 1e-3, name
    black = rb.draw_settings(np.random.default_rng(0), 2, 0.52, c, prm, dominant=0)
    assert np.all(black["pattern"].reshape(2, -1).sum(1) == minority) and np.all(black["dominant"] == 0)


REFERENCE_RUNS, KERNEL_RUNS = 200, 2000


def test_whole_runs_from_independent_draws_agree_with_the_kernel():
    """HC2 at rho* = 0.25 for 200 s: 200 runs of the NumPy reference from its own draws
    (settings, initial timers, every step's uniforms: NumPy's generator) against 2000 kernel
    runs (arena.make_settings, the kernel's keys). Mean consensus times within 3 standard
    errors of their difference (1.1 s at a spread of 15 s: a correct model fails once in
    370 seeds; a 10 % shift of the mean, 5 s, is 4.4 standard errors and fails with
    probability 0.92), the consensus and exit fractions within 3 binomial standard errors,
    and the distributions by a Mann-Whitney test (p > 0.001). Measured: 49.49 s against
    49.52 s. `-m slow` runs the same to see a 5 % shift."""
    _compare_whole_runs(REFERENCE_RUNS, KERNEL_RUNS, seed=1)


@pytest.mark.slow
def test_whole_runs_agree_closely_enough_to_see_a_5_percent_shift():
    """1200 reference runs against 4000 kernel runs: a standard error of about 0.50 s, so
    a 5 % shift (2.5 s) is 5.0 standard errors (power 0.98 at the same 3-error bound)."""
    _compare_whole_runs(1200, 4000, seed=2)


def _compare_whole_runs(n_ref: int, n_kernel: int, seed: int) -> None:
    p = get_preset("paper")
    c, prm = p.config, p.params
    ref = rb.run("hc2", 0.25, n_ref, 200.0, c, prm, seed=seed)
    s = arena.make_settings(jax.random.PRNGKey(seed), n_kernel, 0.25, c, prm)
    res = simulator.simulate(mechanisms.get("hc2"), s, jax.random.split(jax.random.PRNGKey(100 + seed), n_kernel),
                             c, prm, 200.0, early_stop=True)
    t_ref, t_jax = ref["consensus_time"], np.asarray(res.consensus_time)
    a, b = t_ref[~np.isnan(t_ref)], t_jax[~np.isnan(t_jax)]
    se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
    assert abs(a.mean() - b.mean()) <= 3 * se, f"mean T {a.mean():.2f} s (reference) against {b.mean():.2f} s (SE {se:.2f})"
    for name, x, y in (("consensus", ~np.isnan(t_ref), ~np.isnan(t_jax)), ("exit", ref["exit"], np.asarray(res.exit))):
        px, py = x.mean(), y.mean()
        pooled = (x.sum() + y.sum()) / (x.size + y.size)
        se_p = np.sqrt(max(pooled * (1 - pooled), 1.0 / x.size) * (1 / x.size + 1 / y.size))
        assert abs(px - py) <= 3 * se_p, f"{name} fraction {px:.3f} (reference) against {py:.3f}"
    assert stats.mannwhitneyu(a, b).pvalue > 1e-3
