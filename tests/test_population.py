"""Every converged network: the statistics on hand-worked cases, the command end to end."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import benchmark, io, mechanisms
from cdmjax.analysis import population as pop
from cdmjax.commands import evolve, population
from cdmjax.mechanisms.table import pack, rule_table

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)


def test_more_accurate_needs_both_colours_and_counts_a_tie_at_the_ceiling():
    vm, mr = np.array([0.9, 0.8]), np.array([0.85, 0.9])  # best: 0.9 in both colours
    nets = np.array([[0.95, 0.95], [0.95, 0.9], [0.9, 0.95]])
    assert pop.more_accurate(nets, vm, mr).tolist() == [True, False, False]
    # at 100 %: a network at 100 % meets the claim against rules at 100 %, one below does not
    ceiling = np.array([1.0, 1.0])
    assert pop.more_accurate(np.array([[1.0, 1.0], [1.0, 0.99]]), ceiling, ceiling).tolist() == [True, False]


def test_run_shares_count_copies():
    hits = np.array([1, 0, 1, 0], bool)
    copies = np.array([3, 1, 1, 4])
    run = np.array(["a", "a", "b", "b"])
    runs, shares = pop.run_shares(hits, copies, run)
    assert runs.tolist() == ["a", "b"] and shares == pytest.approx([0.75, 0.2])


def test_two_level_bootstrap_resamples_runs_then_genomes():
    # all hits: every draw is 1
    assert np.all(pop.two_level_bootstrap(np.ones(3, bool), np.array([2, 1, 5]), np.array([0, 0, 1]), 200) == 1)
    # one run all hits, one none, one genome each: the mean of two runs drawn with replacement
    # is 0, 1/2 or 1 with probabilities 1/4, 1/2, 1/4
    d = pop.two_level_bootstrap(np.array([True, False]), np.array([1, 1]), np.array([0, 1]), 8000, seed=1)
    freq = [np.mean(d == v) for v in (0.0, 0.5, 1.0)]
    assert freq == pytest.approx([0.25, 0.5, 0.25], abs=0.02)
    # within a run of two equal-copy networks, one hit: a run's share is Binomial(2, 1/2) / 2
    d = pop.two_level_bootstrap(np.array([True, False]), np.array([1, 1]), np.array([0, 0]), 8000, seed=2)
    assert [np.mean(d == v) for v in (0.0, 0.5, 1.0)] == pytest.approx([0.25, 0.5, 0.25], abs=0.02)


def test_the_papers_count_probability_integrates_over_the_share():
    # a share known to be 1/2: P(X >= 7 of 10) = (120 + 45 + 10 + 1) / 1024
    assert pop.predictive_at_least(7, 10, np.full(100, 0.5)) == pytest.approx(176 / 1024)
    assert pop.plug_in_at_least(7, 10, 0.5) == pytest.approx(176 / 1024)
    # draws of mean 1/2 and variance 1/12 (a uniform share): Beta(1, 1), every count 1/11
    draws = 0.5 + np.sqrt(1 / 12) * np.array([-1.0, 1.0])
    assert pop.beta_binomial_at_least(7, 10, draws) == pytest.approx(4 / 11)
    # shares 0 and 1 half the time each: at least 7 of 10 with probability 1/2
    assert pop.predictive_at_least(7, 10, np.array([0.0, 1.0])) == pytest.approx(0.5)


def test_table_features_of_hand_made_tables():
    hc2 = rule_table(mechanisms.get("hc2"), 4)
    assert pop.table_features(hc2, 4) == dict(lean=0, tie_follows_ground=4, tie_white=2)
    white = pack(np.ones(60, bool))  # every input White: each of the 56 non-empty inputs leans White
    assert pop.table_features(white, 4) == dict(lean=56, tie_follows_ground=2, tie_white=4)


def test_converged_runs_are_deduplicated_by_decision_table():
    """The stored seed-0 evolution: every fitness-1 genome counted once, each run's
    networks with distinct tables (no simulation)."""
    from pathlib import Path
    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "evolution"
    tag, runs, empty = population.converged_runs(folder, 1.0, 4)
    assert tag == "s0" and empty == []
    assert sum(int(r.copies.sum()) for r in runs) == 358
    assert sum(len(r.copies) for r in runs) == 270 and sum(int(r.unsure.sum()) for r in runs) == 1
    for r in runs:
        sure = r.tables[~r.unsure].tolist()
        assert len({tuple(t) for t in sure}) == len(sure)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        population.converged_runs(folder / "missing", 1.0, 4)


def test_converged_runs_decide_by_their_evolutions_network():
    """The stored no-bias variant (network ann_no_bias): its runs' tables are those of its
    network, the genomes read without their bias genes, not the paper network's."""
    from pathlib import Path

    from cdmjax.mechanisms.network import sure_table, without_biases
    folder = Path(__file__).resolve().parents[1] / "docs" / "results" / "variants" / "no-bias"
    _, runs, _ = population.converged_runs(folder, 1.0, 4)
    assert runs and {r.network for r in runs} == {"ann_no_bias"}
    genome = runs[0].genomes[0]
    np.testing.assert_array_equal(runs[0].tables[0], np.asarray(sure_table(without_biases(genome), 4).table))
    with_biases = [np.array_equal(r.tables[j], np.asarray(sure_table(r.genomes[j], 4).table))
                   for r in runs for j in range(len(r.copies))]
    assert not all(with_biases)  # the bias genes would have changed some tables


def test_cluster_bootstrap_difference_on_separated_groups():
    v = np.array([1.0, 1.0, 0.0, 0.0, 1.0, 0.0])
    hits = np.array([1, 1, 0, 0, 1, 0], bool)
    run = np.array([0, 0, 1, 1, 2, 2])
    d, lo, hi = pop.cluster_bootstrap_difference(v, hits, run, draws=300)
    assert d == 1.0 and lo == 1.0 and hi == 1.0


@pytest.mark.heavy
def test_networks_in_a_padded_second_block_and_near_a_tie_get_their_own_cells():
    """Ten networks, the ninth near a tie of its table: eight in a first kernel call, two
    in a second padded with copies of the tenth, the tied one's runs again by the direct
    network (simulate's split by form); their cells equal benchmark.run_cell of each
    genome alone (the tied one's as the direct network's)."""
    import jax
    from conftest import crafted_near_ties
    genomes = np.array(jax.random.uniform(jax.random.PRNGKey(7), (10, 19), minval=-3, maxval=3))
    genomes[8] = crafted_near_ties(genomes[8:9], [37])[0]
    ann = mechanisms.get("ann")
    protocol = benchmark.Protocol(settings=2, duration=200.0)
    unsure = np.asarray(ann.unsure_params(jnp.asarray(genomes, jnp.float32), protocol.config.queue_size))
    assert unsure.tolist() == [i == 8 for i in range(10)]
    batched = population.network_cells(genomes, 0.25, "White", protocol)
    times = batched["consensus_time"]
    assert times.shape == (10, 2) and np.isfinite(times[8]).all()
    assert len({tuple(r) for r in times if np.isfinite(r).all()}) >= 3  # the networks' cells differ
    for j, name in ((9, "ann"), (8, "ann_direct")):  # the second block's one sure network; the tied one
        cell = benchmark.run_cell(mechanisms.get(name), 0.25, "White", protocol, mech_params=genomes[j])
        np.testing.assert_array_equal(times[j], cell["consensus_time"])
        np.testing.assert_array_equal(batched["exit"][j], cell["exit"])


@pytest.mark.slow
def test_population_command_benchmarks_each_distinct_network_as_run_cell_would(tmp_path):
    evo = tmp_path / "evo"
    assert evolve.main(["--runs", "2", "--population", "6", "--patterns", "1", "--duration", "8",
                        "--generations", "2", "--out", str(evo)]) == 0
    out = tmp_path / "pop"
    args = ["--evolved", str(evo), "--min-fitness", "0", "--settings", "3", "--duration", "30",
            "--difficulties", "0.25,0.82", "--draws", "50", "--out", str(out)]
    assert population.main(args + ["--limit", "1"]) == 0  # one run's piece, then stop
    assert not (out / "summary.csv").exists()
    assert population.main(args) == 0  # the rest, resumed
    rows = io.read_csv(out / "summary.csv")
    protocol = benchmark.Protocol(settings=3, duration=30.0)
    _, runs, empty = population.converged_runs(evo, 0.0, protocol.config.queue_size)
    assert not empty and len(rows) == sum(len(r.copies) for r in runs)
    assert sum(int(r["copies"]) for r in rows) == 12  # every genome of both runs counted once
    # a network's cell equals benchmark.run_cell of its genome
    run = runs[0]
    cell = benchmark.run_cell(mechanisms.get("ann"), 0.82, "Black", protocol, mech_params=run.genomes[-1])
    batched = population.network_cells(run.genomes, 0.82, "Black", protocol)
    np.testing.assert_array_equal(batched["exit"][-1], cell["exit"])
    np.testing.assert_array_equal(batched["consensus_time"][-1], cell["consensus_time"])
    first = next(r for r in rows if r["replicate"] == "s0" and int(r["run"]) == run.run)
    assert float(first["E_0.82_Black"]) == pytest.approx(
        population.network_cells(run.genomes[:1], 0.82, "Black", protocol)["exit"][0].mean())
    shares = io.read_csv(out / "shares.csv")
    assert {r["level"] for r in shares} == {"run", "replicate", "pooled", "predictor"}
    assert json.loads((out / "protocol.json").read_text())["min_fitness"] == 0.0
    assert population.main(["--evolved", str(tmp_path / "none"), "--out", str(out)]) == 2
