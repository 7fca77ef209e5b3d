import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.swarm import arena, backend, cpu, devices, messaging, rng, simulator
from cdmjax.config import ModelParams, SimConfig, get_preset
from cdmjax.swarm.simulator import Tracker, init_tracker, track
from conftest import flat_state


def settings_and_keys(preset, n, rho=0.25, dominant="White", seed=0):
    s = arena.make_settings(jax.random.PRNGKey(seed), n, rho, preset.config, preset.params, dominant)
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed + 100), i))(jnp.arange(n))
    return s, keys


KEYS4 = jax.random.split(jax.random.PRNGKey(1), 4)  # decision keys of a 4-robot swarm


@pytest.mark.parametrize("preset_name", ["paper", "argos"])
def test_long_run_stays_in_arena_without_nan(preset_name):
    p = get_preset(preset_name)
    s, keys = settings_and_keys(p, 1)
    setting = jax.tree_util.tree_map(lambda x: x[0], s)
    trace, res = simulator.trajectory(mechanisms.get("vm"), setting, keys[0], p.config, p.params, 300.0)
    pos = np.asarray(trace.position)
    r, size = p.params.robot_radius, p.params.arena_size
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(np.asarray(trace.heading)))
    assert pos.min() >= r - 1e-5 and pos.max() <= size - r + 1e-5
    assert np.all(np.isfinite(np.asarray(trace.inputs)))
    # robots really move around the arena
    travelled = np.linalg.norm(pos[-1] - pos[0], axis=-1)
    assert np.median(travelled) > 0.2
    if preset_name == "argos":  # rigid bodies keep apart (up to the one-pass contact solver)
        d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) + 10 * np.eye(20)
        assert d.min() > 2 * r * 0.8


def test_same_seed_same_results_whatever_the_batch(preset):
    s, keys = settings_and_keys(preset, 6)
    mech = mechanisms.get("vm")  # the module's kernels: VM's, with and without early stop, and HC1's
    full = simulator.simulate(mech, s, keys, preset.config, preset.params, 120.0)
    part = simulator.simulate(mech, jax.tree_util.tree_map(lambda x: x[2:5], s), keys[2:5],
                              preset.config, preset.params, 120.0)
    again = simulator.simulate(mech, s, keys, preset.config, preset.params, 120.0)
    for f in ("consensus_time", "correct_time", "final_correct_fraction"):
        a, b, c = (np.asarray(getattr(r, f)) for r in (full, part, again))
        np.testing.assert_array_equal(a[2:5], b)
        np.testing.assert_array_equal(a, c)


def test_early_stop_keeps_the_metrics(preset):
    s, keys = settings_and_keys(preset, 8)
    for name in ("vm", "hc1"):
        mech = mechanisms.get(name)
        full = simulator.simulate(mech, s, keys, preset.config, preset.params, 200.0)
        early = simulator.simulate(mech, s, keys, preset.config, preset.params, 200.0, early_stop=True)  # 20 chunks
        for f in ("consensus_time", "correct_time", "exit", "consensus_opinion"):
            np.testing.assert_array_equal(np.asarray(getattr(full, f)), np.asarray(getattr(early, f)))
        assert int(early.steps[0]) <= int(full.steps[0])


def test_early_stop_is_exact_when_a_wrong_consensus_is_left(preset):
    """VM at rho* = 0.82: run 742 of this draw agrees on Black first, leaves that consensus
    (a stale White entry in a queue) and later reaches White. Stopping at any consensus
    would have lost its exit; stopping only on absorbed states keeps every outcome."""
    s, keys = settings_and_keys(preset, 1024, rho=0.82)
    pick = jnp.array([742, 77, 89, 221, 0, 1])  # 77, 89, 221 also move after a wrong consensus
    s, keys = jax.tree_util.tree_map(lambda x: x[pick], s), keys[pick]
    mech = mechanisms.get("vm")
    full = simulator.simulate(mech, s, keys, preset.config, preset.params, 400.0)
    assert int(full.consensus_opinion[0]) == 0 and bool(full.exit[0])  # wrong first, exit later
    fields = ("consensus_time", "correct_time", "exit", "consensus_opinion")
    for size in (6, 2, 1):
        parts = [simulator.simulate(mech, jax.tree_util.tree_map(lambda x: x[i:i + size], s), keys[i:i + size],
                                    preset.config, preset.params, 400.0, early_stop=True)
                 for i in range(0, 6, size)]
        for f in fields:
            got = np.concatenate([np.asarray(getattr(r, f)) for r in parts])
            np.testing.assert_array_equal(np.asarray(getattr(full, f)), got, err_msg=f"{f}, batch {size}")
    # alone, run 742 is not stopped at its wrong consensus
    alone = simulator.simulate(mech, jax.tree_util.tree_map(lambda x: x[:1], s), keys[:1],
                               preset.config, preset.params, 400.0, early_stop=True)
    assert float(alone.steps[0]) * preset.config.dt >= float(full.correct_time[0])


def test_compacted_early_stop_keeps_the_metrics_and_gives_each_run_its_own_stop(preset, monkeypatch):
    """Early stop by compaction (Execution.compact): the same T_N, E_N and opinions as the
    block's early stop; each run's steps and final fraction are those of the run early-
    stopped alone (its block then stops when it does), and the batch moves into the
    ladder's smaller bucket on the way."""
    s, keys = settings_and_keys(preset, 24, rho=0.52)
    mech = mechanisms.get("vm")
    blocked = devices.Execution(block_size=8)
    compact = devices.Execution(block_size=8, compact=True)
    assert len(simulator.bucket_sizes(24, compact.resolved())) >= 2
    plain = simulator.simulate(mech, s, keys, preset.config, preset.params, 150.0, early_stop=True, chunk_steps=100,
                               execution=blocked)
    take, buckets = simulator._take, []
    monkeypatch.setattr(simulator, "_take", lambda carry, idx: buckets.append(len(idx)) or take(carry, idx))
    got = simulator.simulate(mech, s, keys, preset.config, preset.params, 150.0, early_stop=True, chunk_steps=100,
                             execution=compact)
    for f in ("consensus_time", "correct_time", "exit", "consensus_opinion", "consensus_correct"):
        np.testing.assert_array_equal(np.asarray(getattr(got, f)), np.asarray(getattr(plain, f)), err_msg=f)
    assert min(buckets) < simulator.bucket_sizes(24, compact.resolved())[0]  # the batch did shrink
    steps = np.asarray(got.steps)
    assert steps.min() < steps.max() == 3000  # runs left at their own chunks; some ran to the end
    assert (steps % 100 == 0).all() and (steps <= np.asarray(plain.steps)).all()
    for i in (int(np.argmin(steps)), int(np.argmax(steps)), 5):  # alone, a run's block stops when it does
        alone = simulator.simulate(mech, jax.tree_util.tree_map(lambda x: x[i:i + 1], s), keys[i:i + 1],
                                   preset.config, preset.params, 150.0, early_stop=True, chunk_steps=100,
                                   execution=blocked)
        assert int(alone.steps[0]) == steps[i]
        assert float(alone.final_correct_fraction[0]) == float(got.final_correct_fraction[i])


def test_the_bucket_ladder_of_compaction():
    one = devices.Execution(block_size=256, shard=False).resolved()  # one device: worked by hand
    # 1000 in 4 blocks of 250; then 250, 63 and 16 runs, and 8, the smallest share of a device
    assert simulator.bucket_sizes(1000, one) == [1000, 250, 63, 16, 8]
    assert simulator.bucket_sizes(5, one) == [8]


def test_absorbed_needs_agreeing_queues(preset):
    s, keys = settings_and_keys(preset, 2)
    state = jax.vmap(lambda k, x: simulator.reset(k, x, preset.config, preset.params))(keys, s)
    state = simulator.batch_last(state.replace(key=None))
    n, q = preset.config.n_robots, preset.config.queue_size
    ones = jnp.ones((n, 2), jnp.int32)
    state = state.replace(opinion=ones, queue=state.queue.replace(count=jnp.zeros((n, 2), jnp.int32)))
    assert np.asarray(simulator.absorbed(state)).tolist() == [True, True]  # consensus, empty queues
    ops = jnp.ones((n, q, 2), jnp.int32).at[3, 1, 1].set(0)  # one stale Black entry in run 1
    state = state.replace(queue=state.queue.replace(ops=ops, count=jnp.full((n, 2), 2, jnp.int32)))
    assert np.asarray(simulator.absorbed(state)).tolist() == [True, False]
    # the same entry beyond the filled slots does not count
    state = state.replace(queue=state.queue.replace(count=jnp.full((n, 2), 1, jnp.int32)))
    assert np.asarray(simulator.absorbed(state)).tolist() == [True, True]
    state = state.replace(opinion=ones.at[0, 0].set(0))  # no consensus
    assert np.asarray(simulator.absorbed(state)).tolist() == [False, True]


def test_symmetric_mechanisms_give_identical_mirrored_runs(preset):
    sw, keys = settings_and_keys(preset, 4, dominant="White")
    sb, _ = settings_and_keys(preset, 4, dominant="Black")
    mech = mechanisms.get("vm")
    a = simulator.simulate(mech, sw, keys, preset.config, preset.params, 150.0)
    b = simulator.simulate(mech, sb, keys, preset.config, preset.params, 150.0)
    np.testing.assert_array_equal(np.asarray(a.consensus_time), np.asarray(b.consensus_time))
    oa, ob = np.asarray(a.consensus_opinion), np.asarray(b.consensus_opinion)
    np.testing.assert_array_equal(oa, np.where(ob >= 0, 1 - ob, -1))
    np.testing.assert_array_equal(np.asarray(a.exit), np.asarray(b.exit))


def test_tracker_on_hand_made_histories():
    history = np.array([[1, 0, 1], [1, 1, 1], [0, 0, 0], [1, 1, 1], [0, 0, 1]])
    t = init_tracker()
    for k, ops in enumerate(history, start=1):
        t = track(t, jnp.asarray(ops), 0, k)
    # first consensus (White) at step 2, correct (Black) first at step 3
    assert int(t.consensus_step) == 2 and int(t.consensus_opinion) == 1 and int(t.correct_step) == 3
    t = init_tracker()
    for k, ops in enumerate(history[[0, 4, 0]], start=1):
        t = track(t, jnp.asarray(ops), 1, k)
    assert int(t.consensus_step) == -1 and int(t.correct_step) == -1


def test_results_from_tracker():
    trackers = Tracker(jnp.array([40, -1, 10]), jnp.array([1, -1, 0]), jnp.array([40, -1, 60]), jnp.zeros(3))
    res = simulator._results(trackers, jnp.ones((4, 3), jnp.int32), jnp.array([1, 1, 1]),
                             jnp.array([100, 100, 100]), 0.05)
    np.testing.assert_allclose(np.asarray(res.consensus_time), [2.0, np.nan, 0.5])
    assert np.asarray(res.exit).tolist() == [True, False, True]
    assert np.asarray(res.consensus_correct).tolist() == [True, False, False]
    np.testing.assert_allclose(np.asarray(res.correct_time), [2.0, np.nan, 3.0])


def test_late_window_averages_the_fraction_correct_of_its_steps():
    """Hand-made opinions: 4 robots, White dominant, over 6 steps (1-based)."""
    ops = [[0, 0, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [1, 1, 1, 0], [1, 1, 1, 1], [0, 1, 1, 1]]
    t = init_tracker()
    for k, o in enumerate(ops, start=1):
        t = track(t, jnp.asarray(o), 1, k, late_after=3)  # the last 3 steps: 3/4, 1, 3/4
    assert np.isclose(float(t.late_sum), 2.5)
    res = simulator._results(jax.tree_util.tree_map(lambda x: x[None], t), jnp.asarray(ops[-1])[:, None],
                             jnp.array([1]), jnp.array([6]), 0.05, late_steps=3)
    assert np.isclose(float(res.late_correct_fraction[0]), 2.5 / 3)
    assert np.isclose(float(res.final_correct_fraction[0]), 0.75)
    t0 = init_tracker()
    for k, o in enumerate(ops, start=1):
        t0 = track(t0, jnp.asarray(o), 1, k)  # no window: nothing accumulated
    assert float(t0.late_sum) == 0.0


def test_late_window_in_a_rollout_and_its_checks(preset):
    s, keys = settings_and_keys(preset, 3)
    c, prm = preset.config, preset.params
    mech = mechanisms.get("hc2")
    plain = simulator.simulate(mech, s, keys, c, prm, 30.0)
    late = simulator.simulate(mech, s, keys, c, prm, 30.0, late_window=10.0)
    np.testing.assert_array_equal(np.asarray(plain.late_correct_fraction), np.asarray(plain.final_correct_fraction))
    for f in ("consensus_time", "exit", "final_correct_fraction"):  # the window changes nothing else
        np.testing.assert_array_equal(np.asarray(getattr(plain, f)), np.asarray(getattr(late, f)))
    # the window's average, from the trajectory of run 0: its last 10 s = 200 steps
    trace, _ = simulator.trajectory(mech, jax.tree_util.tree_map(lambda x: x[0], s), keys[0], c, prm, 30.0)
    frac = np.mean(np.asarray(trace.opinion) == int(s.dominant[0]), axis=1)
    assert np.isclose(float(late.late_correct_fraction[0]), frac[-c.n_steps(10.0):].mean(), atol=1e-6)
    with pytest.raises(ValueError, match="early_stop"):
        simulator.simulate(mech, s, keys, c, prm, 30.0, late_window=10.0, early_stop=True)
    with pytest.raises(ValueError, match="late_window"):
        simulator.simulate(mech, s, keys, c, prm, 30.0, late_window=40.0)


def test_one_compiled_kernel_serves_every_duration_and_small_batch(preset):
    """A run's length is traced, not static: durations (and late windows) share a compile,
    and each run still stops at its own length (a shorter run is the longer one's prefix).
    Small batches are padded to one size, so that they share a compile too."""
    s, keys = settings_and_keys(preset, 3)
    c, prm = preset.config, preset.params
    mech = mechanisms.get("vm")
    compiled = simulator._simulate._cache_size
    runs = {30.0: simulator.simulate(mech, s, keys, c, prm, 30.0)}
    kernels = compiled()  # this batch's kernel is compiled now (or was, by an earlier test)
    for duration in (90.0, 150.0):
        runs[duration] = simulator.simulate(mech, s, keys, c, prm, duration)
    assert compiled() == kernels
    simulator.simulate(mech, s, keys, c, prm, 30.0, late_window=10.0)  # a late window: one more kernel
    kernels = compiled()
    simulator.simulate(mech, s, keys, c, prm, 90.0, late_window=20.0)
    assert compiled() == kernels
    for n in (1, 2):  # the first runs of the batch alone: the same kernel, the same runs
        part = jax.tree_util.tree_map(lambda x: x[:n], (s, keys))
        r = simulator.simulate(mech, *part, c, prm, 90.0)
        for f in ("consensus_time", "final_correct_fraction", "steps"):
            np.testing.assert_array_equal(np.asarray(getattr(r, f)), np.asarray(getattr(runs[90.0], f))[:n])
    assert compiled() == kernels
    long = runs[150.0]
    reached = np.asarray(long.consensus_time)
    assert np.any(reached > 30.0) and np.any(reached <= 90.0)  # the prefixes below differ from the long run
    for duration, r in runs.items():
        assert np.all(np.asarray(r.steps) == c.n_steps(duration))
        done = reached <= duration  # reached within the shorter run
        np.testing.assert_array_equal(np.asarray(r.consensus_time)[done], reached[done])
        assert np.all(np.isnan(np.asarray(r.consensus_time)[~done]))


def test_decisions_see_valid_queue_fractions_and_mostly_full_queues(preset):
    # In a traced run every decision's l is a multiple of 1/Q and w is 0 on an empty queue;
    # the range and the clearing are checked on four placed robots below.
    s, keys = settings_and_keys(preset, 1)
    setting = jax.tree_util.tree_map(lambda x: x[0], s)
    trace, _ = simulator.trajectory(mechanisms.get("hc2"), setting, keys[0], preset.config, preset.params, 200.0)
    d = np.asarray(trace.decided)
    x = np.asarray(trace.inputs)[d]
    assert d.sum() > 100
    w, l = x[:, 0], x[:, 1]
    assert np.all(np.isin(l, [0, 0.25, 0.5, 0.75, 1.0]))
    assert np.all((w == 0) | (l > 0))
    assert np.mean(l == 1.0) > 0.5  # with listening kept on, queues are mostly full (Fig. 5)


def test_bad_input_is_rejected_before_compute(preset):
    s, keys = settings_and_keys(preset, 2)
    with pytest.raises(ValueError, match="duration"):
        simulator.simulate(mechanisms.get("vm"), s, keys, preset.config, preset.params, -5.0)
    with pytest.raises(ValueError, match="even"):
        simulator.simulate(mechanisms.get("vm"), s, keys, SimConfig(n_robots=21), preset.params, 10.0)
    with pytest.raises(ValueError, match="batched"):
        simulator.simulate(mechanisms.get("vm"), jax.tree_util.tree_map(lambda x: x[0], s), keys,
                           preset.config, preset.params, 10.0)
    with pytest.raises(ValueError, match="body_model"):
        SimConfig(body_model="jelly").validate()


def test_broadcast_reaches_only_listeners_within_range_and_decision_clears_queue():
    cfg = SimConfig(n_robots=4, listen_during_exploration=False)
    prm = ModelParams()
    setting = arena.Setting(
        pattern=jnp.zeros((20, 20), bool),
        position=jnp.array([[1.0, 1.0], [1.6, 1.0], [1.0, 1.79], [0.3, 0.3]]),  # 60 cm, 79 cm, far
        heading=jnp.zeros(4), opinion=jnp.array([0, 1, 1, 0]), dominant=jnp.int32(0))
    state = simulator.reset(jax.random.PRNGKey(0), setting, cfg, prm)
    state = state.replace(phase=state.phase.replace(disseminating=jnp.array([True, True, True, True]),
                                                  phase_left=jnp.array([2.5, 5.0, 5.0, 2.5])))  # 0 and 3 in their receive window
    mech = mechanisms.get("hc2")
    u = jnp.full((4,), 0.5)
    step = jax.jit(lambda s, t: simulator.step_with_noise(s, t, setting, None, mech, cfg, prm, u, u, KEYS4))
    s1 = step(state, 0)
    ops, _, size = (np.asarray(x) for x in messaging.view(s1.queue))
    ids = np.asarray(s1.queue.ids)
    assert size.tolist() == [1, 0, 0, 0]  # robots 1, 2 are not listening; 3 hears nobody
    assert ids[0, 0] == 1 and ops[0, 0] == 1  # robot 2 at 79 cm is out of range
    # not a broadcast step: nothing new arrives
    s2 = step(s1, 1)
    assert np.asarray(s2.queue.count).tolist() == [1, 0, 0, 0]
    # robot 0 decides on its queue (w = 1 -> White under HC2) and its queue is emptied
    s2 = s2.replace(phase=s2.phase.replace(phase_left=s2.phase.phase_left.at[0].set(0.01)))
    s3 = step(s2, 2)
    assert int(s3.opinion[0]) == 1 and int(s3.queue.count[0]) == 0 and not bool(s3.phase.disseminating[0])
    assert int(s3.opinion[3]) == 0  # undecided robots keep their opinion


@pytest.mark.parametrize("rule", ["vm", pytest.param("hc2", marks=pytest.mark.slow)])
def test_batched_step_equals_each_swarm_stepped_alone(preset, rule):
    """The batch-minor kernel layout: one step of B swarms == B single-swarm steps."""
    s, keys = settings_and_keys(preset, 3)
    c, prm = preset.config, preset.params
    mech = mechanisms.get(rule)
    states, _, st = simulator.start(keys, s, c, prm)
    singles = [simulator.reset(keys[b], jax.tree_util.tree_map(lambda x: x[b], s), c, prm) for b in range(3)]
    step = jax.jit(lambda state, t, setting: simulator.step(state, t, setting, None, mech, c, prm))  # as simulate runs it
    for t in range(25):  # includes polls, ground samples and a broadcast round
        states = step(states, t, st)
        singles = [step(x, t, jax.tree_util.tree_map(lambda y: y[b], s)) for b, x in enumerate(singles)]
    for b, x in enumerate(singles):
        for f in ("position", "heading", "opinion", "queue_ids", "phase_left", "motion"):
            np.testing.assert_array_equal(np.asarray(flat_state(states)[f])[..., b], np.asarray(flat_state(x)[f]))


def test_blocked_rollout_equals_one_batch(preset):
    """Rollouts in blocks (Execution.block_size) give every run the same result."""
    s, keys = settings_and_keys(preset, 7)  # 7 runs in blocks of 2 per device: padded, uneven
    mech = mechanisms.get("vm")
    results = {}
    for block in (None, 2):
        for es in (False, True):
            results[block, es] = simulator.simulate(mech, s, keys, preset.config, preset.params, 100.0,
                                                    early_stop=es, execution=devices.Execution(block_size=block))
    for es in (False, True):
        for f in ("consensus_time", "correct_time", "exit", "final_correct_fraction"):
            np.testing.assert_array_equal(np.asarray(getattr(results[None, es], f)),
                                          np.asarray(getattr(results[2, es], f)))
        assert results[2, es].steps.shape == (7,)


def test_execution_is_checked_and_read_from_the_environment(monkeypatch):
    with pytest.raises(ValueError, match="block_size"):
        devices.Execution(block_size=0)
    monkeypatch.delenv("CDMJAX_POLICY", raising=False)
    monkeypatch.setenv("CDMJAX_BLOCK", "0")
    assert devices.Execution.from_env().block_size is None
    monkeypatch.setenv("CDMJAX_BLOCK", "64")
    assert devices.Execution.from_env() == devices.Execution(block_size=64)
    monkeypatch.setenv("CDMJAX_POLICY", "plain")
    assert devices.Execution.from_env() == devices.Execution(block_size=64, policy="plain")
    monkeypatch.setenv("CDMJAX_POLICY", "tpu-magic")
    with pytest.raises(ValueError, match="unknown backend policy"):
        devices.Execution.from_env()
    monkeypatch.delenv("CDMJAX_POLICY")
    monkeypatch.setenv("CDMJAX_BLOCK", "many")
    with pytest.raises(ValueError, match="CDMJAX_BLOCK"):
        devices.Execution.from_env()
    monkeypatch.delenv("CDMJAX_BLOCK")
    monkeypatch.setenv("CDMJAX_COMPACT", "1")
    assert devices.Execution.from_env() == devices.Execution(compact=True)
    monkeypatch.setenv("CDMJAX_COMPACT", "yes")
    with pytest.raises(ValueError, match="CDMJAX_COMPACT"):
        devices.Execution.from_env()
    with pytest.raises(ValueError, match="compact"):
        devices.Execution(compact="auto")
    assert devices.Execution().resolved().block_size == 256  # on a CPU


def test_unmodulated_dissemination_ignores_the_quality():
    from cdmjax.swarm import phases
    prm = ModelParams()
    u = jnp.array([0.3, 0.3])
    ph = phases.Phase(disseminating=jnp.array([False, False]), phase_left=jnp.array([-0.01, -0.01]),
                      samples=jnp.array([10.0, 10.0]), matches=jnp.array([2.0, 9.0]),
                      heard_once=jnp.array([False, False]), quality=jnp.zeros(2))
    roles = phases.Roles(sender=jnp.zeros(2, bool), listener=jnp.zeros(2, bool), deciding=jnp.zeros(2, bool),
                         ending=jnp.ones(2, bool), sampling=jnp.zeros(2, bool))
    mod, flat = phases.restart(ph, roles, u, prm, True), phases.restart(ph, roles, u, prm, False)
    np.testing.assert_allclose(np.asarray(mod.quality), [0.2, 0.9], rtol=1e-6)  # rho_hat kept for messages
    np.testing.assert_allclose(np.asarray(flat.quality), [0.2, 0.9], rtol=1e-6)
    e = -np.log1p(-0.3) * prm.send_mean
    np.testing.assert_allclose(np.asarray(mod.phase_left), [0.2 * e + 3.0, 0.9 * e + 3.0], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(flat.phase_left), [e + 3.0, e + 3.0], rtol=1e-5)


def test_per_run_model_parameters_equal_separate_calls(preset):
    """run_params: grid points of one shape in one call, each run as if its values were in params."""
    s, keys = settings_and_keys(preset, 6)
    c, prm = preset.config, preset.params
    mech = mechanisms.get("hc2")
    comm = np.array([0.3, 0.7, 0.1, 0.3, 0.5, 0.7], np.float32)
    straight = np.array([40.0, 10.0, 40.0, 5.0, 40.0, 40.0], np.float32)  # used by reset too
    mixed = simulator.simulate(mech, s, keys, c, prm, 150.0, early_stop=True,
                               execution=devices.Execution(block_size=2),
                               run_params=dict(comm_range=comm, straight_mean=straight))
    for i in range(6):
        one = jax.tree_util.tree_map(lambda x: x[i:i + 1], s)
        p_i = prm.replace(comm_range=jnp.float32(comm[i]), straight_mean=jnp.float32(straight[i]))
        alone = simulator.simulate(mech, one, keys[i:i + 1], c, p_i, 150.0)
        for f in ("consensus_time", "correct_time", "exit", "final_correct_fraction"):
            if f == "final_correct_fraction":  # the mixed batch may have stopped early
                continue
            np.testing.assert_array_equal(np.asarray(getattr(mixed, f))[i], np.asarray(getattr(alone, f))[0], err_msg=f)
    plain = simulator.simulate(mech, s, keys, c, prm, 150.0)  # the kernel of `alone` (early stop keeps T_N)
    changed = np.asarray(mixed.consensus_time) != np.asarray(plain.consensus_time)
    assert changed[:5].sum() >= 4  # the per-run values were used (run 5 has the defaults)
    with pytest.raises(ValueError, match="not a scalar ModelParams field"):
        simulator.simulate(mech, s, keys, c, prm, 10.0, run_params=dict(ray_angles=comm))
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        simulator.simulate(mech, s, keys, c, prm, 10.0, run_params=dict(comm_range=comm[:3]))


def test_once_is_its_function_where_live():
    """cpu.once: the function's values (a pytree) where live, zeros of its shapes where not."""
    f = lambda x, y: (x * 2.0 + y, (x > y).astype(jnp.int32))
    x, y = jnp.arange(6.0).reshape(2, 3), jnp.full((2, 3), 2.5)
    run = jax.jit(lambda live, x, y: cpu.once(live, f, x, y))
    for got, want in zip(run(True, x, y), f(x, y)):
        np.testing.assert_array_equal(got, want)
        assert got.dtype == want.dtype
    for got in run(False, x, y):
        np.testing.assert_array_equal(got, np.zeros((2, 3)))


def test_few_finds_every_true_entry_or_says_it_cannot():
    r = np.random.default_rng(3)
    find = jax.jit(cpu.few, static_argnums=1)
    for shape, capacity, p in [((20, 64), 52, 0.01), ((3, 5), 6, 0.3), ((7, 40), 40, 0.1), ((20, 256), 112, 0.003),
                               ((4, 33), 200, 0.9)]:
        for _ in range(20):
            mask = r.random(shape) < p
            index, fits = find(jnp.asarray(mask), capacity)
            index, n = np.asarray(index), mask.sum()
            per_word = max(np.pad(row, (0, -shape[1] % 32)).reshape(-1, 32).sum(1).max() for row in mask)
            assert bool(fits) == (n <= capacity and per_word <= 4)
            if fits:
                assert sorted(index[:n]) == np.flatnonzero(mask).tolist() and np.all(index[n:] == mask.size)
    crowded = np.zeros((2, 64), bool)
    crowded[1, 32:37] = True  # five entries in one word of 32 columns
    assert not bool(find(jnp.asarray(crowded), 52)[1])
    crowded[1, 36] = False
    index, fits = find(jnp.asarray(crowded), 52)
    assert bool(fits) and sorted(np.asarray(index)[:4]) == [96, 97, 98, 99]


@pytest.mark.parametrize("rule", ["vm", pytest.param("hc2", marks=pytest.mark.slow)])
def test_step_draws_the_hashed_uniforms_and_keys(preset, rule):
    """`step` (its uniforms and ground readings shared values, computed once on a CPU) is
    `step_with_noise` given the step's hashed uniforms and keys, bit for bit."""
    s, keys = settings_and_keys(preset, 3)
    c, prm, mech, n = preset.config, preset.params, mechanisms.get(rule), preset.config.n_robots
    states, _, st = simulator.start(keys, s, c, prm)
    step = jax.jit(lambda state, t: simulator.step(state, t, st, None, mech, c, prm))
    noisy = jax.jit(lambda state, t: simulator.step_with_noise(
        state, t, st, None, mech, c, prm, *rng.step_uniforms(state.key, t, n), rng.step_mechanism_keys(state.key, t, n)))
    a = b = states
    for t in range(25):  # includes polls, ground samples and a broadcast round
        a, b = step(a, t), noisy(b, t)
    for f, v in flat_state(a).items():
        np.testing.assert_array_equal(np.asarray(v), np.asarray(flat_state(b)[f]), err_msg=f)


def _decision_case(name, n=20, b=64, deciders=30, q=4, seed=0):
    """Random queues, sensors and keys of b swarms, `deciders` of their robots deciding,
    and params for mechanism `name` (random genomes for any network, registered ones
    included, or HC2's table)."""
    from cdmjax.mechanisms import networks
    from cdmjax.mechanisms.table import rule_table
    r = np.random.default_rng(seed)
    count = r.integers(0, 7, (n, b)).astype(np.int32)
    ids = np.where(np.arange(q)[None, :, None] < np.minimum(count, q)[:, None], r.integers(0, n, (n, q, b)), -1)
    queue = messaging.Queue(jnp.asarray(ids, jnp.int32), jnp.asarray(r.integers(0, 2, (n, q, b)), jnp.int32),
                            jnp.asarray(r.random((n, q, b)), jnp.float32), jnp.asarray(count))
    g, o = (jnp.asarray(r.integers(0, 2, (n, b)), jnp.int32) for _ in range(2))
    own = jnp.asarray(r.random((n, b)), jnp.float32)
    deciding = np.zeros(n * b, bool)
    deciding[r.choice(n * b, deciders, replace=False)] = True
    mech = mechanisms.get(name)
    if networks.evolvable(name.removesuffix("_direct")):
        size = networks.genome_size(name.removesuffix("_direct"))
        params = mech.prepared(jnp.asarray(r.normal(size=(b, size)), jnp.float32), q)
    elif name == "table":
        params = jnp.tile(rule_table(mechanisms.get("hc2"), q)[None], (b, 1))
    else:
        params = None
    keys = jax.random.split(jax.random.PRNGKey(seed), b)
    return mech, jnp.asarray(deciding.reshape(n, b)), keys, queue, g, o, own, params


# One mechanism of each kind the deciding robots' gathering treats apart: a rule drawing
# random words, rules without, one reading qualities, a network by its table and directly,
# and its table alone. Every registered mechanism with -m slow.
DECISION_KINDS = ("vm", "mr", "hc2", "dc", "ann", "ann_direct", "ann_table")


@pytest.mark.parametrize("every", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["kinds", "every"])
def test_decisions_of_the_deciding_robots_alone_are_the_dense_decisions(every):
    """The CPU's step runs the mechanism only on its deciding robots (30 fit the 52 slots
    of 1280 robots; with 200, every robot decides densely): each of them decides as when
    the mechanism runs on every robot (the plain form), for a mechanism of each kind, or
    every registered one without a memory (one with a memory decides in the plain form
    on every backend)."""
    n, b, t = 20, 64, 17
    assert cpu.decision_capacity(n * b) == 52
    names = mechanisms.names() if every else DECISION_KINDS
    for name in (m for m in names if mechanisms.get(m).memory is None):
        mech, few, keys, queue, g, o, own, params = _decision_case(name, n, b, 30)
        many = _decision_case(name, n, b, 200, seed=1)[1]
        words = simulator._Words(lambda: rng.step_mechanism_words(keys, t, n),
                                 lambda robot, swarm: rng.mechanism_words_at(keys, t, robot, swarm))
        def cpu_decisions(d, mech=mech, words=words, queue=queue, g=g, o=o, own=own, params=params):
            with backend.use("cpu", t):
                return simulator._decisions(mech, d, words, queue, g, o, own, params, 4)

        decide = jax.jit(cpu_decisions)
        dense, _ = jax.jit(lambda: simulator._decide(mech, words.every(), messaging.view(queue), g, o, own, params,
                                                     4, 1))()
        for deciding in (few, many):
            d = np.asarray(deciding)
            got = decide(deciding)
            np.testing.assert_array_equal(np.asarray(got)[d], np.asarray(dense)[d], err_msg=name)
            assert got.dtype == jnp.int32


def test_step_and_simulate_refuse_vmap(preset):
    # vmapped, every lax.cond of the step would run both branches: they batch runs themselves
    settings, keys = settings_and_keys(preset, 2)
    mech = mechanisms.get("hc2")
    one = lambda s, k: simulator.simulate(mech, jax.tree_util.tree_map(lambda x: x[None], s), k[None],  # noqa: E731
                                          preset.config, preset.params, 1.0)
    with pytest.raises(ValueError, match="refuse jax.vmap"):
        jax.vmap(one)(settings, keys)
    states, _, st = simulator.start(keys, settings, preset.config, preset.params)
    with pytest.raises(ValueError, match="refuse jax.vmap"):
        jax.vmap(lambda t: simulator.step(states, t, st, None, mech, preset.config, preset.params))(jnp.arange(2))
    # unbatched calls go through, jitted or not
    assert simulator.step(states, 0, st, None, mech, preset.config, preset.params).opinion.shape == (20, 2)
