"""Mechanisms with a per-robot memory (Mechanism.memory): the Bayesian rule on a sequence
worked out by hand, and the simulator keeping, observing and updating a memory as the
mechanism defines it (a counting rule whose memory is checked against the phases)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import benchmark, mechanisms
from cdmjax.mechanisms import Mechanism, Memory, bayesian, make_inputs
from cdmjax.mechanisms.table import rule_table
from cdmjax.swarm import backend, devices, simulator

KEY = jax.random.PRNGKey(0)
STRIDE2 = bayesian.make_params(stride=2)


def decide(belief, ops, o, params=STRIDE2):
    """The Bayesian rule on a queue of opinions `ops` (size len(ops)) and opinion o."""
    q = 4
    queue = jnp.array(list(ops) + [0] * (q - len(ops)), jnp.int32)
    x = make_inputs(queue, jnp.int32(len(ops)), 0.0, float(o), q)
    return bayesian.bayes(KEY, x, params, belief)


def test_bayesian_rule_on_a_sequence_worked_by_hand():
    # I_0.5(a, b) = P(Binomial(a + b - 1, 1/2) >= a) for whole a, b.
    belief = bayesian.init(STRIDE2)
    for g in (1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0):  # samples 2, 4, 6 count: g = 1, 1, 1
        belief = bayesian.observe(belief, jnp.float32(g), STRIDE2)
    assert (int(belief.samples), float(belief.white), float(belief.black)) == (7, 3.0, 0.0)
    # Beta(4, 1): P(f < 0.5) = 0.5^4 = 0.0625, not below 1 - 0.95
    assert float(bayesian.black_probability(belief, STRIDE2)) == pytest.approx(0.0625, abs=1e-6)
    # queue W, B, W: Beta(6, 2): P(Bin(7) >= 6) = 8/128 = 0.0625: undecided, favours White
    opinion, belief = decide(belief, (1, 0, 1), o=0)
    assert (int(opinion), bool(belief.committed), float(belief.white), float(belief.black)) == (1, False, 5.0, 1.0)
    # queue W, W: Beta(8, 2): P(Bin(9) >= 8) = 10/512 = 0.0195 < 0.05: commits to White
    assert float(bayesian.black_probability(belief.replace(white=belief.white + 2), STRIDE2)) == pytest.approx(
        10 / 512, abs=1e-6)
    opinion, belief = decide(belief, (1, 1), o=1)
    assert (int(opinion), bool(belief.committed)) == (1, True)
    # committed for good: four Black messages (Beta(8, 6), favouring White less) change nothing,
    # nor would a posterior that favours Black
    opinion, belief = decide(belief, (0, 0, 0, 0), o=1)
    assert (int(opinion), bool(belief.committed), float(belief.black)) == (1, True, 5.0)
    belief = belief.replace(black=jnp.int32(40))
    assert int(decide(belief, (), o=1)[0]) == 1


def test_bayesian_rule_undecided_cases():
    empty = bayesian.init(None)
    # no evidence: Beta(1, 1), P = 0.5 exactly: keeps its opinion, either one
    assert [int(decide(empty, (), o, None)[0]) for o in (0, 1)] == [0, 1]
    # Black evidence: Beta(1, 3), P(f < 0.5) = I_0.5(1, 3) = P(Bin(3) >= 1) = 1 - 1/8 = 0.875: favours Black
    opinion, belief = decide(empty, (0, 0), o=1, params=None)
    assert (int(opinion), bool(belief.committed)) == (0, False)
    assert float(bayesian.black_probability(belief)) == pytest.approx(0.875, abs=1e-6)
    # Beta(1, 5): 1 - 1/32 = 0.96875 > 0.95: commits to Black
    opinion, belief = decide(belief, (0, 0), o=0, params=None)
    assert (int(opinion), bool(belief.committed)) == (0, True)


def test_the_credible_counts_are_the_binomial_tails():
    # for totals up to 60 (a worked check of the table: the least a whose tail is below 0.05)
    from scipy import stats
    needed = bayesian.needed_counts(0.95, 61)
    for s in range(2, 61):
        least = next(a for a in range(s + 2) if stats.binom.sf(a - 1, s - 1, 0.5) < 0.05)
        assert needed[s] == least, s
    assert needed[10] == 8  # P(Bin(9) >= 8) = 10/512 < 0.05 <= P(Bin(9) >= 7) = 46/512
    with pytest.raises(ValueError, match="threshold"):
        bayesian.make_params(threshold=0.4)
    with pytest.raises(ValueError, match="whole number"):
        bayesian.make_params(prior_white=0.5)


def test_the_normal_approximation_beyond_the_table_is_the_binomial_tail():
    # a table of 64 totals, so that totals 64..2000 take the approximation: it decides as the
    # exact tail except within a count of the boundary, at a few totals
    from scipy import stats
    params = bayesian.make_params(threshold=0.95)
    small = params.replace(needed=bayesian.needed_counts(0.95, 64))
    exact = bayesian.needed_counts(0.95, 2001)
    totals = np.arange(64, 2001)
    counts = exact[totals]
    for offset, want in ((0, True), (-1, False)):
        got = np.asarray(bayesian.credible(jnp.asarray(counts + offset), jnp.asarray(totals), small))
        assert np.mean(got == want) > 0.97, offset
    assert stats.binom.sf(counts[0] - 1, totals[0] - 1, 0.5) < 0.05  # (the exact table's own definition)


def test_a_memory_rule_has_no_decision_table_and_is_called_with_its_memory():
    mech = mechanisms.get("bayes")
    with pytest.raises(ValueError, match="memory"):
        rule_table(mech, 4)
    x = make_inputs(jnp.array([0, 0, 0, 0]), jnp.int32(4), 1.0, 1.0, 4)
    opinion, belief = mech(KEY, x)  # memory defaults to init's: Beta(1, 5) commits to Black
    assert (int(opinion), bool(belief.committed)) == (0, True)


# A rule whose memory counts the robot's ground samples and decisions: a robot turns White
# at its second decision, and its memory is checked against the phases step by step.
def _count_init(params):
    return {"samples": jnp.int32(0), "decisions": jnp.int32(0)}


def _count_observe(memory, g, params):
    return {**memory, "samples": memory["samples"] + 1}


def _count_decide(key, x, params, memory):
    decisions = memory["decisions"] + 1
    return (decisions >= 2).astype(jnp.int32), {**memory, "decisions": decisions}


COUNTER = Mechanism("test_counter", _count_decide, memory=Memory(_count_init, _count_observe))


def test_the_simulator_keeps_observes_and_updates_the_memory(preset, policy=backend.AUTO):
    config, params = preset.config, preset.params
    settings, keys = benchmark.cell_settings(benchmark.Protocol(settings=3, preset=preset), 0.52, "Black")
    states, trackers, settings = simulator.start(keys, settings, config, params)
    states = states.replace(opinion=jnp.zeros_like(states.opinion),
                            memory=simulator.initial_memory(COUNTER, None, config.n_robots, 3))
    every = config.every(config.ground_period)
    zeros = jnp.zeros((config.n_robots, 3), jnp.int32)

    def body(carry, t):  # the memory against the samples and decisions counted from the phases
        states, samples, decisions, wrong = carry
        sampled = ~states.phase.disseminating & (t % every == 0)
        deciding = states.phase.disseminating & (states.phase.phase_left - config.dt <= 0)
        states = simulator.step(states, t, settings, None, COUNTER, config, params, policy=policy)
        samples, decisions = samples + sampled, decisions + deciding
        wrong = wrong + jnp.sum(states.memory["samples"] != samples) + jnp.sum(states.memory["decisions"] != decisions) \
            + jnp.sum(states.opinion != (decisions >= 2))
        return (states, samples, decisions, wrong), None

    (states, samples, decisions, wrong), _ = jax.jit(lambda c: jax.lax.scan(body, c, jnp.arange(800)))(
        (states, zeros, zeros, jnp.int32(0)))  # 40 s
    assert int(wrong) == 0
    assert int(decisions.max()) >= 2 and int(samples.min()) > 0  # the checks saw both events


def test_memory_rule_runs_are_independent_of_their_batch_and_take_their_own_params(preset):
    # 8 runs of 30 s at rho* 0.52 with their own thresholds, as one batch, in two halves and
    # one by one: each run the same bits (one compiled kernel: every call is padded to 8)
    n, duration = 8, 30.0
    settings, keys = benchmark.cell_settings(benchmark.Protocol(settings=n, duration=duration, preset=preset), 0.52,
                                             "White")
    runs = [bayesian.make_params(threshold=t, stride=1) for t in (0.6, 0.95) * (n // 2)]
    per_run = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *runs)
    mech = mechanisms.get("bayes")
    ex = devices.Execution(block_size=None, shard=False)

    def run(lo, hi):
        part = jax.tree_util.tree_map(lambda x: x[lo:hi], (settings, keys, per_run))
        res = simulator.simulate(mech, *part[:2], preset.config, preset.params, duration, mech_params=part[2],
                                 execution=ex)
        return np.asarray(res.final_correct_fraction), np.asarray(res.consensus_time)

    whole = run(0, n)
    halves = [np.concatenate(x) for x in zip(run(0, n // 2), run(n // 2, n))]
    for a, b in zip(whole, halves):
        np.testing.assert_array_equal(a, b)
    for i in (0, 1):
        np.testing.assert_array_equal(run(i, i + 1)[0], whole[0][i:i + 1])
    # the threshold matters: the same settings under 0.95 throughout differ somewhere
    same = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[runs[1]] * n)
    other = simulator.simulate(mech, settings, keys, preset.config, preset.params, duration, mech_params=same,
                               execution=ex)
    assert not np.array_equal(np.asarray(other.final_correct_fraction), whole[0])
