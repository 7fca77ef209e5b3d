"""The vectorised NumPy reference (cdmjax/reference_batch.py): equal to the robot-by-robot
reference step by step, its own initial draws distributed as the kernel's, and whole runs
from its own draws against the kernel's."""

import jax
import jax.numpy as jnp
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


def test_dropping_finished_runs_changes_no_outcome():
    """rb.run drops a run once both its outcomes are final (the correct consensus, or an
    absorbed wrong one): the same consensus times and exits as every run simulated to the
    end (MR at rho* = 0.82, Black dominant: some runs end in each kind of consensus)."""
    p = get_preset("paper")
    c, prm = p.config, p.params
    kept = rb.run("mr", 0.82, 6, 76.0, c, prm, seed=7, dominant=0, drop_finished=False)
    dropped = rb.run("mr", 0.82, 6, 76.0, c, prm, seed=7, dominant=0)
    np.testing.assert_array_equal(dropped["consensus_time"], kept["consensus_time"])
    np.testing.assert_array_equal(dropped["exit"], kept["exit"])
    reached = ~np.isnan(kept["consensus_time"])
    assert np.any(reached & kept["exit"]) and np.any(reached & ~kept["exit"]) and not reached.all()


# Whole runs of the reference (its own draws: settings, initial timers and every step's
# uniforms from NumPy's generator) against the kernel's (arena.make_settings, the kernel's
# keys), cell by cell: the consensus and exit fractions within Z binomial standard errors
# of their difference (pooled), the mean consensus time of the runs that reached one within
# Z standard errors (Welch), and its distribution by a Mann-Whitney test (p > P_MIN); and the
# cells' standardised differences of the mean time and of the exit fraction pooled (their
# sum over the square root of the number of cells within Z), which sees a shift common to
# the cells (the way a slip in shared code shows) below what one cell sees. Each kernel
# cell on its own settings key, the runs in batches of KERNEL_BATCH.
RULES, DIFFICULTIES, COLOURS, DURATION = ("vm", "mr", "hc2"), (0.25, 0.82), ("White", "Black"), 200.0
KERNEL_BATCH = 1000  # benchmark.run_cell's batch: the compiled kernel is the one the paper's tests run


def test_whole_runs_from_independent_draws_agree_with_the_kernel():
    """HC2 at rho* = 0.25 White (where T_N is tight) and at 0.82 Black (the Black world and
    the hard difficulty, where E_N is about 0.75 and the consensus fraction 0.95, so both
    say something), 200 s: 150 reference runs a cell against 500 kernel runs, Z = 3,
    P_MIN = 1e-3 (a correct model fails at most 1.8 % of seeds, Bonferroni over the 8 tests
    that can fail).

    Standard errors of the difference (measured): mean T_N 1.5 s at 0.25 (T_N 50 s) and
    3.2 s at 0.82 (98 s); E_N 0.039 at 0.82. A 10 % shift of the mean consensus time is 3.3
    and 3.1 standard errors, 4.5 pooled: it fails with probability 0.94; a shift of E_N by
    0.15 at 0.82 is 3.8 standard errors (power 0.80). Checked against perturbed references:
    exploration Exp(12 s) instead of Exp(10 s) fails (pooled T_N 6.3 standard errors), so
    does listening in the receive windows only (T_N at 0.82 4.8) and ground samples that
    match the other colour (E_N 0.19 against 1.00); a receive window of 2 s instead of 3 s
    (T_N +4 % at 0.82) passes here and fails the step-by-step test above. `-m slow`
    runs the whole matrix."""
    bad = _compare_cells("hc2", [(0.25, "White"), (0.82, "Black")], n_ref=150, n_kernel=500, seed=1, z=3.0,
                         p_min=1e-3)
    assert not bad, "\n".join(bad)


@pytest.mark.slow
@pytest.mark.parametrize("rule", RULES)
def test_whole_runs_agree_with_the_kernel_for_every_rule_difficulty_and_colour(rule):
    """VM, MR and HC2 at rho* 0.25 and 0.82 in both colours, 300 reference runs a cell
    against 1000 kernel runs, Z = 3.5, P_MIN = 1e-4: a correct model fails at most 0.7 % of
    seeds per rule, 2.1 % for the three (Bonferroni over each rule's 14 tests).

    Standard errors of the mean T_N's difference (from the kernel's spreads), 10 % of T_N in
    them and the power at Z = 3.5, at 0.25 and 0.82: VM 2.4 s (3.8, 0.61) and 4.3 s (3.0,
    0.31), MR 1.6 s (4.2, 0.76) and 2.0 s (4.3, 0.80), HC2 1.1 s (4.6, 0.87) and 2.5 s (3.9,
    0.67); pooled over a rule's four cells a 10 % shift is 6.8 (VM) to 8.6 standard errors
    (power 1.0) and a 5 % shift 3.4 (VM, power 0.46) and 4.3 (MR, HC2, 0.78). Exit
    fractions at 0.82: standard errors 0.030 (VM), 0.033 (MR), 0.030 (HC2); a shift of 0.15
    in one cell is 4.9, 4.6 and 5.1 of them (power 0.92, 0.87, 0.94)."""
    cells = [(rho, dom) for rho in DIFFICULTIES for dom in COLOURS]
    bad = _compare_cells(rule, cells, n_ref=300, n_kernel=1000, seed=2, z=3.5, p_min=1e-4)
    assert not bad, "\n".join(bad)


@pytest.mark.slow
def test_whole_runs_agree_closely_enough_to_see_a_5_percent_shift():
    """HC2 at rho* = 0.25 White, 1200 reference runs against 4000 kernel runs, Z = 3: a
    standard error of about 0.54 s, so a 5 % shift of T_N (2.5 s) is 4.6 standard errors
    (power 0.95)."""
    bad = _compare_cells("hc2", [(0.25, "White")], n_ref=1200, n_kernel=4000, seed=3, z=3.0, p_min=1e-3)
    assert not bad, "\n".join(bad)


def _compare_cells(rule, cells, n_ref, n_kernel, seed, z, p_min) -> list[str]:
    """What disagrees between the reference's and the kernel's runs of `rule` in `cells`;
    each cell's figures printed (`pytest -s`)."""
    p = get_preset("paper")
    c, prm = p.config, p.params
    parts = [arena.make_settings(jax.random.PRNGKey(1000 * seed + i), n_kernel, rho, c, prm, dominant=dom)
             for i, (rho, dom) in enumerate(cells)]
    settings = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)
    keys = jax.random.split(jax.random.PRNGKey(100 + seed), n_kernel * len(cells))
    t_kernel, e_kernel = [], []
    for start in range(0, n_kernel * len(cells), KERNEL_BATCH):  # batches of benchmark.run_cell's size
        part = slice(start, start + KERNEL_BATCH)
        res = simulator.simulate(mechanisms.get(rule), jax.tree_util.tree_map(lambda x: x[part], settings),
                                 keys[part], c, prm, DURATION, early_stop=True)
        t_kernel.append(np.asarray(res.consensus_time, float))
        e_kernel.append(np.asarray(res.exit, bool))
    t_kernel = np.concatenate(t_kernel).reshape(len(cells), n_kernel)
    e_kernel = np.concatenate(e_kernel).reshape(len(cells), n_kernel)
    bad, z_times, z_exits = [], [], []
    for i, (rho, dom) in enumerate(cells):
        ref = rb.run(rule, rho, n_ref, DURATION, c, prm, seed=10 * seed + i, dominant=int(dom == "White"))
        name = f"{rule} rho*={rho:g} {dom}"
        t_ref = ref["consensus_time"]
        a, b = t_ref[~np.isnan(t_ref)], t_kernel[i][~np.isnan(t_kernel[i])]
        se = np.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
        z_time = (a.mean() - b.mean()) / se
        if abs(z_time) > z:
            bad.append(f"{name}: mean T_N {a.mean():.2f} s (reference) against {b.mean():.2f} s (SE {se:.2f})")
        for what, x, y in (("consensus", ~np.isnan(t_ref), ~np.isnan(t_kernel[i])), ("exit", ref["exit"], e_kernel[i])):
            pooled_p = (x.sum() + y.sum()) / (x.size + y.size)
            se_p = np.sqrt(max(pooled_p * (1 - pooled_p), 1.0 / x.size) * (1 / x.size + 1 / y.size))
            z_p = (x.mean() - y.mean()) / se_p
            if abs(z_p) > z:
                bad.append(f"{name}: {what} fraction {x.mean():.3f} (reference) against {y.mean():.3f} (SE {se_p:.3f})")
            if what == "exit":
                z_exits.append(z_p)
        z_times.append(z_time)
        p_mw = stats.mannwhitneyu(a, b).pvalue
        print(f"{name}: T_N {a.mean():.1f} / {b.mean():.1f} s (SE {se:.2f}, z {z_time:+.2f}), consensus "
              f"{np.mean(~np.isnan(t_ref)):.3f} / {np.mean(~np.isnan(t_kernel[i])):.3f}, E_N {ref['exit'].mean():.3f} / "
              f"{e_kernel[i].mean():.3f} (SE {se_p:.3f}, z {z_p:+.2f}), Mann-Whitney p {p_mw:.2g}")
        if p_mw <= p_min:
            bad.append(f"{name}: consensus times' distributions differ (Mann-Whitney p = {p_mw:.2g})")
    for what, zs in (("mean T_N", np.asarray(z_times)), ("exit fraction", np.asarray(z_exits))):
        if abs(zs.sum()) / np.sqrt(zs.size) > z:
            bad.append(f"{rule} pooled over {zs.size} cells: the {what} differences sum to {zs.sum():.2f} "
                       f"standard errors ({zs.round(2).tolist()})")
    return bad
