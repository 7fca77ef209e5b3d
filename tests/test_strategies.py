"""The strategy comparison: every strategy starts alike, the counts, the command end to end."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import io
from cdmjax.analysis import strategies as strat
from cdmjax.evolution.loop import Evolution, EvolutionSetup, make_strategy
from cdmjax.commands import compare_strategies
from conftest import cheap_fitness

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

TINY = dict(runs=2, population=6, patterns=1, duration=8.0, generations=2)


def _log(best):  # rows as experiments.evolve writes them
    return [dict(run=r, generation=g + 1, best_fitness=f) for r, row in enumerate(best) for g, f in enumerate(row)]


def test_evaluations_to_reach_a_threshold_on_hand_made_curves():
    best = strat.best_matrix(_log([[0.2, 0.96, 0.9], [0.1, 0.5, 0.95], [0.3, 0.4, 0.5]]))
    assert best.shape == (3, 3)
    np.testing.assert_array_equal(strat.evaluations_to_reach(best, population=50), [100, 150, np.inf])
    row = strat.summary_row("x", best, 50)
    assert row["reached"] == 2 and row["median_evaluations_to_reach"] == 150
    assert row["final_best_median"] == 0.9 and row["evaluations"] == 150
    # a median over seeds where most never reached the threshold is inf
    assert strat.summary_row("y", best[[0, 2, 2]], 50)["median_evaluations_to_reach"] == np.inf
    rows = [strat.summary_row("slow", best[[1, 1, 1]], 50), strat.summary_row("fast", best, 50)]
    assert strat.fewest_evaluations(rows) == "slow"  # same median: more seeds reached it
    assert strat.fewest_evaluations([rows[0], dict(rows[1], median_evaluations_to_reach=100.0)]) == "fast"
    assert strat.fewest_evaluations([strat.summary_row("never", best[[2]], 50)]) is None
    # sustained: the mean of the last 10 generations; here 0.9 for 9 generations, then 1.0
    curve = np.array([[0.9] * 9 + [1.0] * 6])
    np.testing.assert_allclose(strat.running_mean(curve, 10)[0], [0.91, 0.92, 0.93, 0.94, 0.95, 0.96])
    np.testing.assert_array_equal(strat.evaluations_to_sustain(curve, 50), [14 * 50])
    np.testing.assert_array_equal(strat.evaluations_to_sustain(np.full((1, 20), 0.94), 50), [np.inf])
    np.testing.assert_array_equal(strat.evaluations_to_sustain(np.ones((1, 10)), 50), [500])
    assert strat.fewest_evaluations([strat.summary_row("c", curve, 50)], "sustain") == "c"
    with pytest.raises(ValueError, match="generations 1..G"):
        strat.best_matrix(_log([[0.2, 0.3]])[1:])


@pytest.mark.heavy
def test_every_strategy_starts_from_the_same_uniform_population():
    ga = cheap_fitness(Evolution(EvolutionSetup(strategy="paper_ga", **TINY))).init()
    for name in ("CMA_ES", "Open_ES_Adam", "SimpleGA"):
        s = cheap_fitness(Evolution(EvolutionSetup(strategy=name, **TINY))).init()
        np.testing.assert_array_equal(np.asarray(s.population), np.asarray(ga.population))
        np.testing.assert_array_equal(np.asarray(s.fitness), np.asarray(ga.fitness))
        assert float(jnp.max(jnp.abs(s.population))) <= 0.5
        if hasattr(s.strategy_state, "mean"):  # distribution-based: centred on the best genome
            best = np.asarray(ga.population)[np.arange(2), np.asarray(ga.fitness).argmax(1)]
            np.testing.assert_array_equal(np.asarray(s.strategy_state.mean), best)


def test_open_es_adam_uses_adam_and_needs_an_even_population():
    es = make_strategy("Open_ES_Adam", 6)
    state = es.init(jnp.zeros(2, jnp.uint32), jnp.zeros(es.num_dims), es.default_params)
    assert "ScaleByAdamState" in repr(state.opt_state)
    with pytest.raises(ValueError, match="even"):
        EvolutionSetup(strategy="Open_ES_Adam", population=7).validate()


# The benchmark of the best networks (four more kernels) with -m slow; the default run
# evolves, draws the curves, resumes and refuses bad input.
@pytest.mark.heavy
@pytest.mark.parametrize("bench", [0, pytest.param(4, marks=pytest.mark.slow)])
def test_comparison_end_to_end_resumes_and_refuses_bad_input(tmp_path, capsys, bench):
    out = tmp_path / "cmp"
    args = ["--strategies", "paper_ga,Open_ES_Adam", "--runs", "2", "--generations", "2", "--population", "6",
            "--patterns", "1", "--benchmark-settings", str(bench), "--benchmark-difficulties", "0.52",
            "--benchmark-duration", "20", "--out", str(out), "--", "--duration", "8"]
    assert compare_strategies.main(args) == 0
    md = (out / "strategies.md").read_text()
    assert "| paper_ga | " in md and "| Open_ES_Adam | " in md and ("rho* 0.52" in md) == bool(bench)
    assert (out / "curves.png").exists() and (out / "paper_ga" / "benchmark" / "summary.csv").exists() == bool(bench)
    (panel,) = json.loads((out / "curves.json").read_text())
    for line in panel["lines"][:2]:  # each strategy's median best F over its seeds, per generation
        name = line["label"].split(" ")[0]
        log = io.read_csv(out / name / "log.csv")
        best = np.array([[float(r["best_fitness"]) for r in log if int(r["run"]) == k] for k in (0, 1)])
        assert line["x"] == [6.0, 12.0] and line["y"] == [pytest.approx(v) for v in np.median(best, axis=0)]
    if bench:
        counts = json.loads((out / "benchmark_counts.json").read_text())
        assert counts["paper_ga"]["0.52"]["networks"] == 2
    before = (out / "strategies.csv").read_text()
    capsys.readouterr()
    assert compare_strategies.main(args) == 0  # finished evolutions and cells are reused
    assert "finished earlier" in capsys.readouterr().err
    assert (out / "strategies.csv").read_text() == before
    for bad in (["--strategies", "paper_ga,nope"], ["--runs", "0"], ["--threshold", "1.5"],
                ["--benchmark-difficulties", "1.3"]):
        assert compare_strategies.main(bad + ["--out", str(tmp_path / "bad")]) == 2
        assert not (tmp_path / "bad").exists()


def test_the_benchmark_of_the_strategies_runs_under_the_preset_they_evolved_under(tmp_path, monkeypatch):
    """The flags after -- go to evolve; a --preset among them reaches the benchmark too
    (evolve and benchmark are replaced by recorders: no simulation)."""
    from cdmjax.commands import benchmark, compare_strategies, evolve

    calls = {}

    def fake_evolve(argv):
        calls["evolve"] = argv
        return 0

    class Stop(Exception):
        pass

    def fake_benchmark(argv):
        calls["benchmark"] = argv
        raise Stop

    monkeypatch.setattr(evolve, "main", fake_evolve)
    monkeypatch.setattr(benchmark, "main", fake_benchmark)
    argv = ["--strategies", "paper_ga", "--runs", "2", "--generations", "2", "--population", "6",
            "--benchmark-settings", "3", "--out", str(tmp_path / "c"), "--", "--preset", "paper:ray_range=0.09"]
    with pytest.raises(Stop):
        compare_strategies.main(argv)
    assert calls["evolve"][-2:] == ["--preset", "paper:ray_range=0.09"]
    b = calls["benchmark"]
    assert b[b.index("--preset") + 1] == "paper:ray_range=0.09"
    assert compare_strategies.evolve_preset(compare_strategies.parse_args(["--out", "x"])) == "paper"
