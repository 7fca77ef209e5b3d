import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.mechanisms import make_inputs
from conftest import batch_inputs, crafted_near_ties


def apply(name, inputs, key=jax.random.PRNGKey(0)):
    fn = mechanisms.get(name).fn
    keys = jax.random.split(key, inputs.size.shape[0])
    return np.asarray(jax.vmap(fn, in_axes=(0, 0, None))(keys, inputs, None))


def test_virtual_sensors():
    rows, x = batch_inputs()
    for (ops, size, g, o), w, l in zip(rows, np.asarray(x.w), np.asarray(x.l)):
        assert l == size / 4
        assert w == (sum(ops) / size if size else 0.0)


def test_majority_rule_every_input():
    rows, x = batch_inputs()
    for (ops, size, g, o), out in zip(rows, apply("mr", x)):
        white = sum(ops[:size]) + o
        black = size + 1 - white
        expected = 1 if white > black else 0 if black > white else o
        assert out == expected, (ops, size, g, o)


def test_hc1_every_input():
    rows, x = batch_inputs()
    for (ops, size, g, o), out in zip(rows, apply("hc1", x)):
        w = sum(ops[:size]) / size if size else 0.0
        assert out == int(0.75 * w + 0.25 * g >= 0.5), (ops, size, g, o)


def test_hc2_every_input():
    rows, x = batch_inputs()
    for (ops, size, g, o), out in zip(rows, apply("hc2", x)):
        w = sum(ops[:size]) / size if size else 0.0
        expected = o if size == 0 else 1 if w >= 0.75 else 0 if w <= 0.25 else g
        assert out == expected, (ops, size, g, o)


def test_voter_model_picks_a_queue_entry_every_input():
    rows, x = batch_inputs()
    for seed in range(5):
        for (ops, size, g, o), out in zip(rows, apply("vm", x, jax.random.PRNGKey(seed))):
            if size == 0:
                assert out == o
            else:
                assert out in ops[:size]


def test_voter_model_is_uniform_over_entries():
    # queue [1, 0, 0, 0]: White with probability exactly 1/4
    n = 20000
    x = make_inputs(jnp.tile(jnp.array([1, 0, 0, 0]), (n, 1)), jnp.full((n,), 4), jnp.zeros(n), jnp.zeros(n))
    p = apply("vm", x, jax.random.PRNGKey(1)).mean()
    assert abs(p - 0.25) < 4 * np.sqrt(0.25 * 0.75 / n)
    # queue [1, 1, 0] of size 3: White with probability 2/3
    x = make_inputs(jnp.tile(jnp.array([1, 1, 0, 0]), (n, 1)), jnp.full((n,), 3), jnp.zeros(n), jnp.zeros(n))
    p = apply("vm", x, jax.random.PRNGKey(2)).mean()
    assert abs(p - 2 / 3) < 4 * np.sqrt(2 / 9 / n)


def test_ann_decides_white_iff_its_output_is_at_least_one_half():
    """Closed forms: with every weight zero the network outputs sigmoid(output bias) on
    every input, so it decides White everywhere for a bias of 0.1, Black for -0.1, and
    White for 0 (sigmoid(0) = 0.5, which the paper's rounding sends up)."""
    from jax.flatten_util import ravel_pytree

    from cdmjax.mechanisms import network as ann_mod

    assert ann_mod.N_GENES == 19
    params = ann_mod.NETWORK.init(jax.random.PRNGKey(0), jnp.zeros((ann_mod.N_INPUTS,)))
    assert sum(x.size for x in jax.tree_util.tree_leaves(params)) == ann_mod.N_GENES
    zero = jax.tree_util.tree_map(jnp.zeros_like, params)
    rows, x = batch_inputs()
    for bias, expected in ((0.1, 1), (-0.1, 0), (0.0, 1)):
        p = {"params": {**zero["params"], "output": {**zero["params"]["output"],
                                                     "bias": jnp.full_like(zero["params"]["output"]["bias"], bias)}}}
        genome = ravel_pytree(p)[0]
        np.testing.assert_array_equal(ann_mod.unravel(genome)["params"]["output"]["bias"], np.float32([bias]))
        out = np.asarray(jax.vmap(mechanisms.ann, in_axes=(None, 0, None))(jax.random.PRNGKey(0), x, genome))
        assert np.all(out == expected), bias


def test_ann_matches_hand_written_network():
    from cdmjax.mechanisms import network as ann_mod

    genome = jnp.arange(19, dtype=jnp.float32) / 19 - 0.5
    p = ann_mod.unravel(genome)
    feats = jnp.array([0.25, 1.0, 1.0, 0.0])
    sig = lambda z: 1 / (1 + np.exp(-z))
    h = sig(np.asarray(feats) @ np.asarray(p["params"]["hidden"]["kernel"]) + np.asarray(p["params"]["hidden"]["bias"]))
    y = sig(h @ np.asarray(p["params"]["output"]["kernel"]) + np.asarray(p["params"]["output"]["bias"]))[0]
    assert np.isclose(float(ann_mod.network_output(genome, feats)), y, atol=1e-6)
    assert np.array_equal(np.asarray(ann_mod.ravel(p)), np.asarray(genome))


def test_unknown_mechanism_is_rejected():
    with pytest.raises(ValueError, match="unknown mechanism"):
        mechanisms.get("telepathy")


def test_registering_a_new_rule_needs_no_simulator_change():
    from cdmjax.mechanisms import Mechanism

    def always_white(key, x, params):
        return jnp.int32(1)

    m = mechanisms.register(Mechanism("test_always_white", always_white), overwrite=True)
    assert mechanisms.get("test_always_white") is m
    # the unchanged simulator and benchmark run it: every robot turns White at its first
    # decision, so White-dominant runs all exit and Black-dominant ones never do
    from cdmjax import benchmark
    protocol = benchmark.Protocol(settings=4, duration=150.0)
    white = benchmark.run_cell(m, 0.52, "White", protocol)
    black = benchmark.run_cell(m, 0.52, "Black", protocol)
    assert white["exit"].all() and not black["exit"].any()
    assert (black["consensus_opinion"] == 1).all()  # a (wrong) White consensus
    assert (white["consensus_opinion"] == 1).all() and np.all(white["consensus_time"] <= 150.0)


def test_direct_comparison_adopts_only_a_better_quality():
    """DC picks an entry as VM does and adopts it only if its sender's quality is higher."""
    dc = mechanisms.get("dc")
    assert dc.absorbing and not dc.modulated and mechanisms.get("vm").modulated
    keys = jax.random.split(jax.random.PRNGKey(3), 64)
    q = jnp.array([1, 1, 1, 0])  # three White entries

    def decide(quality, own, size=3, o=0):
        x = make_inputs(q, jnp.int32(size), 0, o, 4, quality=jnp.asarray(quality, jnp.float32),
                        own_quality=jnp.float32(own))
        return np.asarray(jax.vmap(dc.fn, in_axes=(0, None, None))(keys, x, None))

    assert (decide([0.9, 0.9, 0.9, 0.0], 0.5) == 1).all()  # every pick better: adopt White
    assert (decide([0.3, 0.3, 0.3, 0.0], 0.5) == 0).all()  # every pick worse: keep Black
    assert (decide([0.5, 0.5, 0.5, 0.0], 0.5) == 0).all()  # equal is not better
    assert (decide([0.9, 0.9, 0.9, 0.0], 0.5, size=0) == 0).all()  # empty queue: keep
    mixed = decide([0.9, 0.1, 0.1, 0.0], 0.5)  # only the first entry is better: about 1/3 adopt
    assert 0 < mixed.mean() < 0.7
    vm_pick = np.asarray(jax.vmap(lambda k: jnp.floor(jax.random.uniform(k) * 3))(keys)).astype(int)
    np.testing.assert_array_equal(mixed, (vm_pick == 0).astype(int))  # the same pick as VM


def test_majority_rule_ties_go_to_a_given_colour():
    """Ties keep o by default; with params they go to that colour (the ARGoS code's ties)."""
    mr = mechanisms.get("mr").fn
    key = jax.random.PRNGKey(0)
    tie = make_inputs(jnp.array([1, 0, 1, 0]), jnp.int32(3), 0, 0, 4)  # 2 White vs 1 Black + own Black
    assert int(mr(key, tie, None)) == 0 and int(mr(key, tie, jnp.int32(1))) == 1
    assert int(mr(key, tie, jnp.int32(0))) == 0
    even = make_inputs(jnp.array([1, 0, 0, 0]), jnp.int32(1), 0, 1, 4)  # 1 White + own White vs nothing: White
    assert int(mr(key, even, jnp.int32(0))) == 1  # a clear majority ignores the tie colour
    clear = make_inputs(jnp.array([0, 0, 0, 0]), jnp.int32(3), 0, 1, 4)  # 3 Black vs own White
    assert int(mr(key, clear, jnp.int32(1))) == 0


def test_hc3_evo2_every_input_and_its_colour_symmetry():
    rows, x = batch_inputs()
    out = apply("hc3_evo2", x)
    by_input = {}
    for (ops, size, g, o), d in zip(rows, out):
        white = sum(ops[:size])
        black = size - white
        if size == 0:
            expected = o
        elif white == black:
            expected = g
        else:
            majority = int(white > black)
            unanimous_long = min(white, black) == 0 and size >= 3
            expected = g if (g == o != majority and not unanimous_long) else majority
        assert d == expected, (ops, size, g, o)
        by_input[(tuple(ops[:size]), g, o)] = int(d)
    # swapping every colour swaps the decision
    for (ops, g, o), d in by_input.items():
        assert by_input[(tuple(1 - v for v in ops), 1 - g, 1 - o)] == 1 - d
    # hand-worked: one White message against Black ground and opinion -> Black; three -> White
    assert by_input[((1,), 0, 0)] == 0 and by_input[((1, 1, 1), 0, 0)] == 1


def test_pick_is_indexing_clamped_to_the_queue():
    from cdmjax.mechanisms import pick
    values = jnp.asarray([3, 5, 7, 9])
    for i in range(-2, 7):
        assert int(pick(values, jnp.int32(i))) == int(values[min(max(i, 0), 3)])


def test_hc3_is_hc2_but_for_a_three_to_one_queue_that_g_and_o_contradict():
    rows, x = batch_inputs()
    out, hc2 = apply("hc3", x), apply("hc2", x)
    by_input = {}
    for (ops, size, g, o), d, d2 in zip(rows, out, hc2):
        white = sum(ops[:size])
        w = white / size if size else 0.0
        overruled = size > 0 and ((w == 0.75 and g == o == 0) or (w == 0.25 and g == o == 1))
        assert d == (g if overruled else d2), (ops, size, g, o)
        by_input[(tuple(ops[:size]), g, o)] = int(d)
    for (ops, g, o), d in by_input.items():  # colour-symmetric
        assert by_input[(tuple(1 - v for v in ops), 1 - g, 1 - o)] == 1 - d
    assert by_input[((1, 0, 0, 0), 1, 1)] == 1 and by_input[((1, 0, 0, 0), 1, 0)] == 0


def test_the_decision_table_lists_every_input_and_equals_the_network_on_each():
    from cdmjax.mechanisms.network import decision_table
    from cdmjax.mechanisms.table import lookup, table_index, table_inputs
    rows, inputs = batch_inputs()
    x = table_inputs(4)
    assert x.size.shape == (60,)
    # every queue content maps to the table entry built from its size, White count, g, o
    for (queue, size, g, o), i in zip(rows, range(len(rows))):
        j = table_index(size, sum(queue[:size]), g, o)
        for f in ("w", "l", "g", "o"):
            assert float(getattr(x, f)[j]) == float(getattr(inputs, f)[i])
    genomes = jax.random.uniform(jax.random.PRNGKey(7), (300, mechanisms.N_GENES), minval=-2, maxval=2)
    tables = jax.vmap(lambda g: decision_table(g, 4))(genomes)
    assert tables.shape == (300, 2) and tables.dtype == jnp.uint32
    direct = jax.vmap(lambda g: jax.vmap(lambda xi: mechanisms.ann(None, xi, g))(inputs))(genomes)
    looked_up = jax.vmap(lambda t: jax.vmap(lambda xi: lookup(None, xi, t))(inputs))(tables)
    np.testing.assert_array_equal(np.asarray(looked_up), np.asarray(direct))
    assert 0.2 < float(np.mean(np.asarray(direct))) < 0.8  # both decisions occur


def _float32_decisions(genome, x):
    """(4, entries) decisions of the network on features x (entries, 4), evaluated four
    float32 ways: flax, and numpy with the hidden and output sums left to right, right to
    left and in pairs."""
    from cdmjax.mechanisms.network import network_output, unravel
    p = jax.tree_util.tree_map(np.asarray, unravel(jnp.asarray(genome)))["params"]
    w1, b1, w2, b2 = p["hidden"]["kernel"], p["hidden"]["bias"], p["output"]["kernel"][:, 0], p["output"]["bias"][0]
    f32 = np.float32
    sig = lambda a: f32(1) / (f32(1) + np.exp(-a, dtype=f32))  # noqa: E731

    def layer(terms, bias, order):  # terms (entries, n) products, float32
        cols = [terms[:, i] for i in range(terms.shape[1])] + [np.broadcast_to(bias, terms.shape[:1])]
        if order == "reverse":
            cols = cols[::-1]
        if order == "pairs":
            while len(cols) > 1:
                cols = [cols[i] + cols[i + 1] if i + 1 < len(cols) else cols[i] for i in range(0, len(cols), 2)]
            return cols[0]
        total = cols[0]
        for c in cols[1:]:
            total = (total + c).astype(f32)
        return total

    out = [np.asarray(network_output(jnp.asarray(genome), jnp.asarray(x))) >= 0.5]
    for order in ("forward", "reverse", "pairs"):
        h = np.stack([sig(layer(x * w1[:, k], b1[k], order)) for k in range(w1.shape[1])], axis=1)
        out.append(sig(layer(h * w2, b2, order)) >= 0.5)
    return np.stack(out)


def test_unsure_inputs_hold_every_float32_disagreement_of_the_network():
    from cdmjax.mechanisms.network import unsure_inputs
    from cdmjax.mechanisms.table import table_inputs
    x = np.asarray(table_inputs(4).features(), np.float32)
    rng = np.random.default_rng(0)
    genomes = rng.normal(0, 1.5, (400, mechanisms.N_GENES)).astype(np.float32)
    crafted = crafted_near_ties(genomes[:200], rng.integers(0, 60, 200))
    disagreements = 0
    for g in np.concatenate([genomes, crafted]):
        d = _float32_decisions(g, x)
        differ = np.any(d != d[0], axis=0)
        unsure = np.asarray(unsure_inputs(jnp.asarray(g), jnp.asarray(x)))
        assert not np.any(differ & ~unsure), np.nonzero(differ & ~unsure)
        disagreements += int(differ.sum())
    assert disagreements > 0  # the near ties do split the four evaluations
    flags = jax.vmap(lambda g: jnp.any(unsure_inputs(g, jnp.asarray(x))))(jnp.asarray(crafted))
    assert bool(jnp.all(flags))  # every crafted near tie is unsure
    assert float(jnp.mean(jax.vmap(lambda g: jnp.any(unsure_inputs(g, jnp.asarray(x))))(jnp.asarray(genomes)))) < 0.02


def test_ann_decides_as_the_direct_network_in_the_kernel():
    # "ann" decides by its table where the table is sure, and runs the direct network
    # for the runs of an unsure genome (again, after the whole batch by the table: the
    # split by form before launch): the outcomes of either batch equal "ann_direct"'s
    from cdmjax.config import get_preset
    from cdmjax.mechanisms.network import sure_table
    from cdmjax.swarm import arena
    from cdmjax.swarm.simulator import simulate
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(1), 32, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(2), 32)
    genomes = np.array(jax.random.uniform(jax.random.PRNGKey(3), (32, mechanisms.N_GENES), minval=-2, maxval=2))
    with_tie = genomes.copy()
    with_tie[5] = crafted_near_ties(genomes[5:6], [37])[0]
    unsure = lambda g: np.asarray(jax.vmap(lambda x: sure_table(x, 4).unsure)(jnp.asarray(g)))  # noqa: E731
    assert not unsure(genomes).any() and unsure(with_tie).sum() == 1
    for batch, names in ((genomes, ("ann", "ann_direct")), (with_tie, ("ann", "ann_direct"))):
        results = [simulate(mechanisms.get(m), settings, keys, p.config, p.params, 60.0, mech_params=jnp.asarray(batch))
                   for m in names]
        for r in results[1:]:
            for f in ("consensus_time", "correct_time", "final_correct_fraction"):
                np.testing.assert_array_equal(np.asarray(getattr(r, f)), np.asarray(getattr(results[0], f)))
        assert len(set(np.asarray(results[0].final_correct_fraction).round(3))) > 3  # the genomes behave differently


@pytest.mark.slow  # a kernel of its own; the table against the network in the default run
def test_ann_table_runs_as_ann_on_genomes_its_table_is_sure_of():
    from cdmjax.config import get_preset
    from cdmjax.swarm import arena
    from cdmjax.swarm.simulator import simulate
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(1), 32, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(2), 32)
    genomes = jnp.asarray(jax.random.uniform(jax.random.PRNGKey(3), (32, mechanisms.N_GENES), minval=-2, maxval=2))
    a, b = (simulate(mechanisms.get(m), settings, keys, p.config, p.params, 60.0, mech_params=genomes)
            for m in ("ann", "ann_table"))
    for f in ("consensus_time", "correct_time", "final_correct_fraction"):
        np.testing.assert_array_equal(np.asarray(getattr(b, f)), np.asarray(getattr(a, f)))


def test_unsure_runs_run_the_fallback_alone_before_launch_and_the_whole_batch_at_run_time():
    from cdmjax.mechanisms import Mechanism
    from cdmjax.config import get_preset
    from cdmjax.swarm import arena
    from cdmjax.swarm.simulator import simulate
    # params c in {0, 1, 2}: the prepared form adopts c % 2 and is unsure for c = 2; the
    # fallback adopts the opposite, 1 - c % 2, for every run of the batch
    fallback = Mechanism("test_fallback", lambda key, x, c: 1 - c % 2)
    m = Mechanism("test_sure", lambda key, x, p: p[0], prepare=lambda c, q: (c % 2, c == 2), fallback=fallback,
                  unsure=lambda p: p[1])
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(1), 4, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    opinions = lambda c: simulate(m, settings, keys, p.config, p.params, 120.0,  # noqa: E731
                                  mech_params=jnp.asarray(c, jnp.int32)).consensus_opinion
    run = lambda c: np.asarray(opinions(c))  # noqa: E731
    np.testing.assert_array_equal(run([0, 1, 0, 1]), [0, 1, 0, 1])
    # concrete params, split by form before launch: the unsure run alone by the fallback
    np.testing.assert_array_equal(run([0, 1, 2, 1]), [0, 1, 1, 1])
    np.testing.assert_array_equal(run([2, 2, 2, 2]), [1, 1, 1, 1])
    # traced params: the form chosen at run time, the fallback for the whole batch
    np.testing.assert_array_equal(np.asarray(jax.jit(opinions)(jnp.array([0, 1, 2, 1]))), [1, 0, 1, 0])
    np.testing.assert_array_equal(np.asarray(jax.jit(opinions)(jnp.array([0, 1, 0, 1]))), [0, 1, 0, 1])
    # known params inside a trace of one's own: the run-time choice, not a host read of a tracer
    assert jax.eval_shape(lambda: opinions(np.array([0, 1, 2, 1]))).shape == (4,)
    x = make_inputs(jnp.zeros(4, jnp.int32), jnp.int32(0), 1.0, 1.0)  # called on one robot: per params
    assert [int(m(None, x, jnp.int32(c))) for c in (0, 1, 2)] == [0, 1, 1]
    with pytest.raises(ValueError, match="together"):
        Mechanism("bad", lambda key, x, p: p, fallback=fallback)
    with pytest.raises(ValueError, match="other flags"):
        Mechanism("bad", lambda key, x, p: p, absorbing=True, fallback=fallback, unsure=lambda p: p)


def test_a_mechanism_may_prepare_its_params_once_per_run():
    from cdmjax.mechanisms import Mechanism
    from cdmjax.config import get_preset
    from cdmjax.swarm import arena
    from cdmjax.swarm.simulator import simulate
    # params (B,) colours; prepare turns each run's into its opposite, fn adopts it
    m = Mechanism("test_prepared", lambda key, x, colour: colour, prepare=lambda c, q: (1 - c) * (q == 4))
    p = get_preset("paper")
    settings = arena.make_settings(jax.random.PRNGKey(1), 4, 0.52, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(2), 4)
    res = simulate(m, settings, keys, p.config, p.params, 120.0, mech_params=jnp.array([0, 1, 0, 1], jnp.int32))
    np.testing.assert_array_equal(np.asarray(res.consensus_opinion), [1, 0, 1, 0])
    assert m.prepared(jnp.int32(1), 4, batched=False) == 0 and m.prepared(None, 4) is None
