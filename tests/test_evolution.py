import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from cdmjax import io
from cdmjax.config import get_preset
from cdmjax.evolution.individuals import load_individuals
from cdmjax.evolution import paper_ga
from cdmjax.evolution.fitness import FitnessTask, environments, evaluate, swarm_fitness
from cdmjax.evolution.loop import Evolution, EvolutionSetup, load_checkpoint, make_strategy, saved_setup, source_population
from cdmjax.mechanisms.network import N_GENES
from cdmjax.commands import evolve
from conftest import cheap_fitness, crafted_near_ties

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)


def test_roulette_frequencies_are_proportional_to_fitness():
    score = jnp.array([0.0, 1.0, 2.0, 3.0, 4.0])
    n = 50000
    idx = np.asarray(paper_ga.roulette(jax.random.PRNGKey(0), score, n))
    counts = np.bincount(idx, minlength=5)
    assert counts[0] == 0
    expected = n * np.asarray(score[1:]) / 10.0
    assert stats.chisquare(counts[1:], expected).pvalue > 1e-3


def test_all_zero_fitness_selects_uniformly():
    idx = np.asarray(paper_ga.roulette(jax.random.PRNGKey(1), jnp.zeros(4), 40000))
    counts = np.bincount(idx, minlength=4)
    assert stats.chisquare(counts).pvalue > 1e-3
    ga = paper_ga.PaperGA(8, jnp.zeros(N_GENES))
    pop = paper_ga.initial_population(jax.random.PRNGKey(0), 8, N_GENES)
    state = ga.init(jax.random.PRNGKey(0), pop, jnp.zeros(8), ga.default_params)
    offspring, _ = ga.ask(jax.random.PRNGKey(2), state, ga.default_params)
    assert np.all(np.isfinite(np.asarray(offspring)))


def test_elite_is_kept_bit_exact_and_mutation_share_is_0_2():
    ga = paper_ga.PaperGA(50, jnp.zeros(N_GENES))
    params = ga.default_params
    pop = paper_ga.initial_population(jax.random.PRNGKey(3), 50, N_GENES)
    fitness = -jnp.linspace(0.1, 0.9, 50)  # told -F: genome 49 is the best
    state = ga.init(jax.random.PRNGKey(0), pop, fitness, params)
    offspring, _ = ga.ask(jax.random.PRNGKey(4), state, params)
    np.testing.assert_array_equal(np.asarray(offspring[0]), np.asarray(pop[49]))
    # every other offspring is a parent with some genes moved by at most 0.4
    changed, total = 0, 0
    for child in np.asarray(offspring[1:]):
        d = np.abs(np.asarray(pop) - child[None])
        parent = np.argmin((d > 0).sum(1) + d.sum(1) * 1e-3)
        diff = d[parent]
        assert np.all(diff <= 0.4 + 1e-6)
        changed += int((diff > 0).sum())
        total += diff.size
    share = changed / total
    assert abs(share - 0.2) < 4 * np.sqrt(0.2 * 0.8 / total)
    assert np.all(np.abs(np.asarray(pop)) <= 0.5)


def test_told_fitness_updates_the_state():
    ga = paper_ga.PaperGA(6, jnp.zeros(N_GENES))
    pop = paper_ga.initial_population(jax.random.PRNGKey(3), 6, N_GENES)
    state = ga.init(jax.random.PRNGKey(0), pop, -jnp.arange(6.0), ga.default_params)
    assert float(state.best_fitness) == -5.0
    np.testing.assert_array_equal(np.asarray(state.best_solution), np.asarray(pop[5]))


TINY = FitnessTask(patterns=2, rho=0.25, duration=60.0)


def constant_white_genome():
    g = np.zeros(N_GENES, np.float32)
    g[15] = 10.0  # output bias (ravel order: hidden bias, hidden kernel, output bias, output kernel)
    return jnp.asarray(g)


def test_fitness_on_crafted_swarms():
    assert np.isclose(float(swarm_fitness(jnp.array([1.0, 0.9, 0.95, 1.0]))), 0.9)
    p = get_preset("paper")
    task = FitnessTask(patterns=2, rho=0.25, duration=150.0)  # long enough for every robot to decide
    settings, keys = environments(jax.random.PRNGKey(0), task, p.config, p.params)
    assert np.array_equal(np.asarray(settings.dominant), [1, 1, 0, 0])
    # a network that always answers White: every robot White after its first decision,
    # so F = 1 in White-dominant and 0 in Black-dominant environments -> min 0
    from cdmjax.swarm.simulator import simulate
    from cdmjax import mechanisms
    g = constant_white_genome()
    res = simulate(mechanisms.get("ann"), settings, keys, p.config, p.params, task.duration,
                   mech_params=jnp.broadcast_to(g, (4, N_GENES)))
    np.testing.assert_allclose(np.asarray(res.final_correct_fraction), [1, 1, 0, 0])
    f = evaluate(g[None], settings, keys, task, p.config, p.params)
    assert float(f[0]) == 0.0


def test_batched_evaluation_equals_one_by_one():
    p = get_preset("paper")
    settings, keys = environments(jax.random.PRNGKey(1), TINY, p.config, p.params)
    genomes = paper_ga.initial_population(jax.random.PRNGKey(2), 4, N_GENES) * 8
    batched = np.asarray(evaluate(genomes, settings, keys, TINY, p.config, p.params))
    single = [float(evaluate(genomes[i:i + 1], settings, keys, TINY, p.config, p.params)[0]) for i in range(4)]
    np.testing.assert_array_equal(batched, single)
    # with a run axis in front as well
    two = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), settings)
    runs = np.asarray(evaluate(jnp.stack([genomes, genomes]), two, jnp.stack([keys, keys]), TINY,
                               p.config, p.params))
    np.testing.assert_array_equal(runs, np.stack([batched, batched]))


def test_init_range_of_the_paper_ga_is_honoured():
    setup = EvolutionSetup(runs=1, population=6, generations=1, patterns=1, duration=2.0)
    narrow = cheap_fitness(Evolution(setup, es_params=paper_ga.Params(init_range=0.05))).init()
    wide = cheap_fitness(Evolution(setup)).init()
    assert float(jnp.max(jnp.abs(narrow.population))) <= 0.05
    assert 0.3 < float(jnp.max(jnp.abs(wide.population))) <= 0.5
    # the setup's fields are the same values: stored with it, so that a resume keeps them
    wider = dataclasses.replace(setup, init_range=2.0, mutation_range=0.1)
    evo = Evolution(wider)
    assert (evo.es_params.init_range, evo.es_params.mutation_range) == (2.0, 0.1)
    assert 1.2 < float(jnp.max(jnp.abs(cheap_fitness(evo).init().population))) <= 2.0


def test_unknown_strategy_and_bad_setup_are_rejected():
    with pytest.raises(ValueError, match="unknown strategy"):
        make_strategy("hill_dancing", 10)
    with pytest.raises(ValueError, match="population"):
        EvolutionSetup(population=1).validate()
    with pytest.raises(ValueError, match="difficulty"):
        EvolutionSetup(rho=2.0).validate()


TINY_ARGS = ["--runs", "2", "--population", "6", "--patterns", "1", "--duration", "8"]


def test_every_generation_is_evaluated_by_one_compiled_kernel():
    """The first generation's evaluation and the later ones' call one compiled kernel
    (the generation placed as the state's): a second compile costs as much as the whole
    evaluation kernel's first, several seconds per evolution."""
    from cdmjax.evolution.loop import _replicated_jit
    evo = Evolution(EvolutionSetup(runs=2, population=6, generations=3, patterns=1, duration=2.0))
    evo._kernel = _replicated_jit(lambda pop, keys, generation: jnp.tanh(pop.sum(axis=-1)) + generation)
    state = evo.step(evo.step(evo.init()))
    assert int(state.generation) == 3 and evo._kernel._cache_size() == 1


def test_resume_is_bit_identical_to_a_straight_run(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(a), "--checkpoint-every", "1"]) == 0
    assert evolve.main(TINY_ARGS + ["--generations", "2", "--out", str(b)]) == 0
    # without --resume an existing evolution is not overwritten
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(b)]) == 2
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(b), "--resume"]) == 0
    ja = json.loads((a / "best_individuals.json").read_text())
    jb = json.loads((b / "best_individuals.json").read_text())
    assert ja["individuals"] == jb["individuals"]
    assert _log_without_wall(a) == _log_without_wall(b)
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(tmp_path / "none"), "--resume"]) == 2
    # analyze re-simulates each best network in the environments of its generation and checks its F
    from cdmjax.commands.analyze import evaluation_rows
    rows = evaluation_rows(a)
    assert [r["network"] for r in rows] == ["evo0", "evo1"] and {r["evaluations"] for r in rows} == {2}
    assert [r["fitness"] for r in rows] == pytest.approx([i["fitness"] for i in ja["individuals"]], abs=1e-6)
    ja["individuals"][1]["fitness"] += 0.25
    (a / "best_individuals.json").write_text(json.dumps(ja))
    with pytest.raises(ValueError, match="run 1: re-simulated fitness"):
        evaluation_rows(a)


def _log_without_wall(folder):
    rows = io.read_csv(folder / "log.csv")
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_log_has_wall_times_and_snapshots_every_k_generations(tmp_path):
    out = tmp_path / "e"
    assert evolve.main(TINY_ARGS + ["--generations", "5", "--snapshot-every", "2", "--out", str(out)]) == 0
    rows = io.read_csv(out / "log.csv")
    assert list(rows[0]) == evolve.LOG_FIELDS and len(rows) == 2 * 5
    walls = [float(r["wall_s"]) for r in rows]
    assert all(w > 0 for w in walls)
    assert walls[0] == walls[1]  # one wall time per generation, on each run's row
    assert sorted(p.name for p in (out / "snapshots").iterdir()) == ["best_gen0002.json", "best_gen0004.json"]
    snap = load_individuals(out / "snapshots" / "best_gen0004.json")
    assert [i["generation"] for i in snap] == [4, 4]
    # the snapshot is the best genome of that generation: resuming a 4-generation run gives it
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(tmp_path / "f")]) == 0
    assert load_individuals(tmp_path / "f") == snap
    assert evolve.main(TINY_ARGS + ["--snapshot-every", "0", "--out", str(tmp_path / "g")]) == 2


def test_checkpoint_older_than_a_setup_field_resumes_under_its_default(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(a)]) == 0
    assert evolve.main(TINY_ARGS + ["--generations", "2", "--out", str(b)]) == 0
    # make b's checkpoint look like one written before `fresh_environments` and `wall_s` existed
    with np.load(b / "checkpoint.npz") as z:
        arrays = {k: z[k] for k in z.files}
    setup = json.loads(str(arrays["setup"]))
    del setup["fresh_environments"]
    log = [{k: v for k, v in r.items() if k != "wall_s"} for r in json.loads(str(arrays["log"]))]
    arrays.update(setup=np.array(json.dumps(setup)), log=np.array(json.dumps(log)))
    io.atomic_write_npz(b / "checkpoint.npz", **arrays)
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--out", str(b), "--resume"]) == 0
    assert load_individuals(a) == load_individuals(b)
    assert _log_without_wall(a) == _log_without_wall(b)
    assert [r["wall_s"] for r in io.read_csv(b / "log.csv")][:4] == ["", "", "", ""]
    # a field the code does not know is a different setup, not a default
    setup["fresh_environments"], setup["from_the_future"] = True, 1
    arrays.update(setup=np.array(json.dumps(setup)))
    io.atomic_write_npz(b / "checkpoint.npz", **arrays)
    assert evolve.main(TINY_ARGS + ["--generations", "6", "--out", str(b), "--resume"]) == 2


@pytest.mark.slow
@pytest.mark.parametrize("strat", ["CMA_ES", "SimpleGA", "Open_ES_Adam"])
def test_evosax_strategy_runs_end_to_end(tmp_path, strat):
    """evosax's strategies through `evolve` (-m slow). In the default run the paper's GA
    runs in most tests here, and test_strategies' comparison runs Open_ES_Adam end to end."""
    out = tmp_path / strat
    assert evolve.main(TINY_ARGS + ["--generations", "3", "--strategy", strat, "--out", str(out)]) == 0
    doc = json.loads((out / "best_individuals.json").read_text())
    assert len(doc["individuals"]) == 2 and len(doc["individuals"][0]["genome"]) == N_GENES
    log = (out / "log.csv").read_text().splitlines()
    assert log[0].startswith("run,generation,best_fitness,mean_fitness") and len(log) == 1 + 2 * 3


def test_mean_and_min_fitness_aggregate_the_simulated_fractions_and_bad_setups_are_refused():
    p = get_preset("paper")
    settings, keys = environments(jax.random.PRNGKey(1), TINY, p.config, p.params)
    genomes = paper_ga.initial_population(jax.random.PRNGKey(2), 4, N_GENES) * 8
    from cdmjax import mechanisms
    from cdmjax.swarm.simulator import simulate
    res = simulate(mechanisms.get("ann"), jax.tree_util.tree_map(lambda x: jnp.tile(x, (4,) + (1,) * (x.ndim - 1)),
                                                                   settings),
                   jnp.tile(keys, (4, 1)), p.config, p.params, TINY.duration,
                   mech_params=jnp.repeat(genomes, 4, axis=0))
    frac = np.asarray(res.final_correct_fraction).reshape(4, 4)
    mean = FitnessTask(patterns=2, rho=0.25, duration=60.0, aggregate="mean")
    np.testing.assert_allclose(np.asarray(evaluate(genomes, settings, keys, mean, p.config, p.params)),
                               frac.mean(1), rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(evaluate(genomes, settings, keys, TINY, p.config, p.params)),
                                  frac.min(1))
    with pytest.raises(ValueError, match="fitness"):
        EvolutionSetup(fitness="median").validate()
    with pytest.raises(ValueError, match="network"):
        EvolutionSetup(network="vm").validate()


def test_half_empty_network_sees_w_one_half_only_on_an_empty_queue():
    from cdmjax import mechanisms
    from cdmjax.mechanisms import make_inputs
    g = np.zeros(N_GENES, np.float32)
    g[3 + 0 * 3] = 1.0  # w -> h0
    g[16], g[15] = 20.0, -20.0 * (1 / (1 + np.exp(-0.25)))  # White iff sigmoid(w) > sigmoid(0.25)
    g = jnp.asarray(g)
    key = jax.random.PRNGKey(0)
    empty = make_inputs(jnp.zeros(4, jnp.int32), jnp.int32(0), 1.0, 1.0)
    black = make_inputs(jnp.zeros(4, jnp.int32), jnp.int32(2), 1.0, 1.0)
    assert int(mechanisms.get("ann")(key, empty, g)) == 0  # w = 0 reads like Black
    assert int(mechanisms.get("ann_half_empty")(key, empty, g)) == 1  # w = 0.5
    assert int(mechanisms.get("ann_half_empty")(key, black, g)) == 0  # a real Black queue is unchanged


def test_snapshots_follow_accuracy_and_bias_over_generations(tmp_path):
    from cdmjax.commands import snapshots
    evo = tmp_path / "e"
    assert evolve.main(TINY_ARGS + ["--generations", "4", "--snapshot-every", "2", "--out", str(evo)]) == 0
    out = tmp_path / "s"
    args = ["--evolved", str(evo), "--difficulties", "0.52", "--settings", "3", "--duration", "40", "--out", str(out)]
    assert snapshots.main(args) == 0
    rows = io.read_csv(out / "snapshots.csv")
    assert {(r["generation"], r["network"]) for r in rows} == {(g, n) for g in ("2", "4") for n in ("evo0", "evo1")}
    summary = io.read_csv(out / "snapshot_summary.csv")
    assert [r["generation"] for r in summary] == ["2", "4"]
    by = {(r["generation"], r["network"], r["dominant"]): float(r["E_N"]) for r in rows}
    bias = np.median([abs(by["4", n, "White"] - by["4", n, "Black"]) for n in ("evo0", "evo1")])
    assert float(summary[1]["median_colour_bias"]) == pytest.approx(bias)
    assert (out / "fig_snapshots.png").stat().st_size > 0
    import json
    counts, biases = json.loads((out / "fig_snapshots.json").read_text())  # one line per difficulty each
    assert counts["lines"][0]["x"] == [2.0, 4.0] and biases["lines"][0]["x"] == [2.0, 4.0]
    assert counts["lines"][0]["y"] == [float(r["more_accurate_both_colours"]) for r in summary]
    assert biases["lines"][0]["y"] == [pytest.approx(100 * float(r["median_colour_bias"])) for r in summary]
    assert snapshots.main(["--evolved", str(tmp_path / "none"), "--out", str(tmp_path / "x")]) == 2
    # the preset: the evolution's own by default (its snapshots' setup), or --preset
    assert json.loads((out / "protocol.json").read_text())["model"]["ray_range"] == pytest.approx(0.08)
    for f in (evo / "snapshots").glob("*.json"):
        doc = json.loads(f.read_text())
        doc["setup"]["preset"] = "paper:ray_range=0.09"
        f.write_text(json.dumps(doc))
    assert snapshots.main(args[:-1] + [str(tmp_path / "s2")]) == 0
    assert json.loads((tmp_path / "s2" / "protocol.json").read_text())["model"]["ray_range"] == pytest.approx(0.09)
    assert snapshots.main(args[:-1] + [str(tmp_path / "s3"), "--preset", "paper:ray_range=0.07"]) == 0
    assert json.loads((tmp_path / "s3" / "protocol.json").read_text())["model"]["ray_range"] == pytest.approx(0.07)


def test_fitness_variants_on_hand_made_fractions():
    f = jnp.array([[1.0, 0.9, 0.5, 0.8]])
    assert np.isclose(float(swarm_fitness(f, "min")[0]), 0.5)
    assert np.isclose(float(swarm_fitness(f, "mean")[0]), 0.8)
    assert np.isclose(float(swarm_fitness(f, "late")[0]), 0.5)  # the same aggregates, of late fractions
    assert np.isclose(float(swarm_fitness(f, "late-mean")[0]), 0.8)
    assert np.isclose(float(swarm_fitness(f, "area")[0]), 0.5)  # and of whole-run averages
    assert np.isclose(float(swarm_fitness(f, "area-mean")[0]), 0.8)
    with pytest.raises(ValueError, match="fitness"):
        swarm_fitness(f, "median")


def test_default_durations_keep_the_papers_number_of_consensus_times():
    from cdmjax.evolution.fitness import default_durations
    assert default_durations((0.25, 0.52, 0.67, 0.82)) == (200.0, 280.0, 350.0, 430.0)
    assert default_durations((0.25,), 100.0) == (100.0,)
    t = FitnessTask(difficulties=(0.25, 0.82), durations=(60.0, 90.0))
    assert t.levels == ((0.25, 60.0), (0.82, 90.0)) and t.environments == 12


def test_late_fitness_of_a_constant_white_network():
    p = get_preset("paper")
    late = FitnessTask(patterns=2, rho=0.25, duration=150.0, aggregate="late-mean", late_window=20.0)
    settings, keys = environments(jax.random.PRNGKey(0), late, p.config, p.params)
    g = constant_white_genome()[None]
    # every robot White from its first decision on (all decided well before the last 20 s):
    # late fractions 1, 1, 0, 0 -> late-mean 0.5, late (min) 0
    assert np.isclose(float(evaluate(g, settings, keys, late, p.config, p.params)[0]), 0.5)
    assert float(evaluate(g, settings, keys, late.replace(aggregate="late"), p.config, p.params)[0]) == 0.0


def test_area_fitness_is_the_fraction_correct_averaged_over_every_step():
    from cdmjax import mechanisms
    from cdmjax.swarm.simulator import trajectory
    p = get_preset("paper")
    task = FitnessTask(patterns=1, difficulties=(0.25, 0.82), durations=(12.0, 16.0), aggregate="area-mean")
    settings, keys = environments(jax.random.PRNGKey(3), task, p.config, p.params)
    genome = paper_ga.initial_population(jax.random.PRNGKey(4), 1, N_GENES)[0] * 8
    want = []
    for e, dur in enumerate((12.0, 12.0, 16.0, 16.0)):
        setting = jax.tree_util.tree_map(lambda x: x[e], settings)
        trace, _ = trajectory(mechanisms.get("ann"), setting, keys[e], p.config, p.params, dur, mech_params=genome)
        opinions = np.asarray(trace.opinion)  # (steps, N), the opinions after each step
        want.append((opinions == int(setting.dominant)).mean())
    got = float(evaluate(genome[None], settings, keys, task, p.config, p.params)[0])
    assert 0.0 < got < 1.0 and np.isclose(got, np.mean(want), atol=1e-6)
    assert np.isclose(float(evaluate(genome[None], settings, keys, task.replace(aggregate="area"), p.config,
                                     p.params)[0]), min(want), atol=1e-6)


def test_a_second_stage_starts_from_the_first_stages_last_population(tmp_path):
    from cdmjax.commands import evolve
    first, second = tmp_path / "first", tmp_path / "second"
    assert evolve.main(TINY_ARGS + ["--generations", "3", "--out", str(first)]) == 0
    # the same task as the first stage (its compiled evaluation serves both); a second stage
    # with another fitness is the same path with one more flag
    stage2 = TINY_ARGS + ["--seed", "1", "--start-from", str(first), "--out", str(second)]
    assert evolve.main(stage2 + ["--generations", "1"]) == 0
    one = EvolutionSetup(**saved_setup(json.loads((first / "setup.json").read_text())))
    a, _ = load_checkpoint(first / "checkpoint.npz", Evolution(one))
    two = EvolutionSetup(**saved_setup(json.loads((second / "setup.json").read_text())))
    assert two.init_from == str(first / "checkpoint.npz") and (two.seed, one.seed) == (1, 0)
    b, _ = load_checkpoint(second / "checkpoint.npz", Evolution(two))
    np.testing.assert_array_equal(np.asarray(b.population), np.asarray(a.population))
    assert int(b.generation) == 1 and not np.array_equal(np.asarray(b.fitness), np.asarray(a.fitness))
    assert evolve.main(stage2 + ["--generations", "2", "--resume"]) == 0  # resumes like any run
    # a source of another shape, or none, is refused before any compute
    assert evolve.main(["--runs", "3"] + TINY_ARGS[2:] + ["--start-from", str(first), "--out", str(tmp_path / "x")]) == 2
    assert evolve.main(TINY_ARGS + ["--start-from", str(tmp_path / "none"), "--out", str(tmp_path / "y")]) == 2
    with pytest.raises(ValueError, match=r"evolved the network 'ann' \(19 genes\); this setup's 'ann_hidden4' has 25"):
        source_population(EvolutionSetup(**{**saved_setup(json.loads((first / "setup.json").read_text())),
                                            "network": "ann_hidden4", "init_from": str(first / "checkpoint.npz")}))


@pytest.mark.heavy
def test_several_difficulties_each_with_its_own_length():
    from cdmjax import mechanisms
    from cdmjax.swarm import arena
    from cdmjax.swarm.simulator import simulate
    p = get_preset("paper")
    multi = FitnessTask(patterns=2, difficulties=(0.25, 0.82), durations=(40.0, 60.0), aggregate="mean")
    settings, keys = environments(jax.random.PRNGKey(5), multi, p.config, p.params)
    assert keys.shape[0] == 8
    single, k1 = environments(jax.random.PRNGKey(5), TINY, p.config, p.params)  # the first block: the paper's draw
    np.testing.assert_array_equal(np.asarray(settings.pattern[:4]), np.asarray(single.pattern))
    black = (~np.asarray(settings.pattern)).sum(axis=(1, 2))
    assert black[:2].tolist() == [arena.minority_tiles(0.25)] * 2 and black[4:6].tolist() == [arena.minority_tiles(0.82)] * 2
    genomes = paper_ga.initial_population(jax.random.PRNGKey(2), 3, N_GENES) * 8
    got = np.asarray(evaluate(genomes, settings, keys, multi, p.config, p.params))
    want = []
    for gnm in genomes:
        fr = []
        for lo, dur in ((0, 40.0), (4, 60.0)):
            s = jax.tree_util.tree_map(lambda x: x[lo:lo + 4], settings)
            res = simulate(mechanisms.get("ann"), s, keys[lo:lo + 4], p.config, p.params, dur,
                           mech_params=jnp.broadcast_to(gnm, (4, N_GENES)))
            fr.append(np.asarray(res.final_correct_fraction))
        want.append(np.concatenate(fr).mean())
    np.testing.assert_allclose(got, want, rtol=1e-6)


@pytest.mark.parametrize("kw,match", [(dict(difficulties=(0.25, 0.82), durations=(100.0,)), "one per difficulty"),
                                      (dict(difficulties=(0.25, 1.5)), "rho"),
                                      (dict(fitness="late", late_window=300.0), "late_window"),
                                      (dict(difficulties=(0.25,), durations=(float("inf"),)), "duration")])
def test_bad_multi_difficulty_setups_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        EvolutionSetup(**kw).validate()


@pytest.mark.slow
def test_multi_difficulty_late_evolution_end_to_end_resumes_and_re_simulates(tmp_path):
    # -m slow: its evolution and analysis kernels serve no other test; the default run checks a
    # multi-difficulty evaluation against separate simulations (above), the late fitness, resume
    # and analyze's re-simulation on the paper's task (test_resume_is_bit_identical_to_a_straight_run)
    from cdmjax.commands import analyze, evolve
    args = ["--runs", "2", "--population", "4", "--difficulties", "0.25,0.82", "--durations", "20,30",
            "--fitness", "late", "--late-window", "10", "--patterns", "1", "--out", str(tmp_path / "e")]
    assert evolve.main(args + ["--generations", "2"]) == 0
    assert evolve.main(args + ["--generations", "3", "--resume"]) == 0
    log = io.read_csv(tmp_path / "e" / "log.csv")
    assert sorted({int(r["generation"]) for r in log}) == [1, 2, 3]
    # analyze re-simulates each best network in its last evaluations and checks its stored F
    assert analyze.main(["--evolved", str(tmp_path / "e"), "--duration", "20", "--out", str(tmp_path / "a")]) == 0
    rows = io.read_csv(tmp_path / "a" / "evaluations.csv")
    assert len(rows) == 2 and {r["evaluations"] for r in rows} == {"4"}
    assert evolve.main(["--difficulties", "0.25,x", "--out", str(tmp_path / "bad")]) == 2


@pytest.mark.slow
def test_evolving_the_table_network_gives_the_anns_log(tmp_path):
    # ann (the table where sure) and ann_direct (the network robot by robot): the same
    # fitness here; the log counts the unsure genomes. (ann_table, the table alone, runs
    # ann's own path when no genome is unsure, as here; its count is None, tested below.)
    # -m slow: ann_direct's kernel is the costliest to compile; the default run checks the
    # two in the kernel (test_mechanisms.py::test_ann_decides_as_the_direct_network_in_the_kernel).
    logs = {}
    for net in ("ann", "ann_direct"):
        assert evolve.main(TINY_ARGS + ["--generations", "3", "--network", net, "--out", str(tmp_path / net)]) == 0
        logs[net] = io.read_csv(tmp_path / net / "log.csv")
    key = lambda r: (r["run"], r["generation"], r["best_fitness"], r["mean_fitness"], r["min_fitness"])
    assert [key(r) for r in logs["ann"]] == [key(r) for r in logs["ann_direct"]]
    assert {r["unsure_genomes"] for r in logs["ann"]} == {"0"} and {r["unsure_genomes"] for r in logs["ann_direct"]} == {""}


def test_the_evolution_counts_the_genomes_its_table_is_unsure_of():
    evo = Evolution(EvolutionSetup(runs=2, population=3, patterns=1, duration=8.0))
    pop = np.array(jax.random.uniform(jax.random.PRNGKey(0), (2, 3, N_GENES), minval=-0.5, maxval=0.5))
    pop[1, 2] = crafted_near_ties(pop[1, 2:], [21])[0]
    assert evo.unsure_genomes(pop).tolist() == [0, 1]
    assert Evolution(EvolutionSetup(runs=2, population=3, network="ann_table")).unsure_genomes(pop) is None


def test_compare_logs_finds_the_first_differing_generation(tmp_path):
    from cdmjax.commands import compare_logs
    a, b = tmp_path / "a", tmp_path / "b"
    rows = [dict(run=r, generation=g, best_fitness=0.5, mean_fitness=0.25, min_fitness=0.0, wall_s=1.0)
            for g in (1, 2, 3) for r in (0, 1)]
    io.atomic_write_csv(a / "log.csv", rows)
    io.atomic_write_csv(b / "log.csv", rows[:4] + [dict(rows[4], mean_fitness=0.3), rows[5]])
    assert compare_logs.compare(a, a) == dict(common=3, identical=3, first_difference=None, last_common=3)
    assert compare_logs.compare(a, b)["first_difference"] == 3
    assert compare_logs.main([str(a), str(b)]) == 1 and compare_logs.main([str(a), str(a)]) == 0
    assert compare_logs.main([str(a), str(tmp_path / "none")]) == 2


def test_gaussian_mutation_moves_every_gene_by_a_step_of_sd_0_2_and_keeps_the_elite():
    ga = paper_ga.PaperGA(200, jnp.zeros(N_GENES), mutation="gaussian")
    params = ga.default_params
    pop = paper_ga.initial_population(jax.random.PRNGKey(3), 200, N_GENES)
    fitness = -jnp.linspace(0.1, 0.9, 200)  # told -F: genome 199 is the best
    offspring, _ = ga.ask(jax.random.PRNGKey(4), ga.init(jax.random.PRNGKey(0), pop, fitness, params), params)
    np.testing.assert_array_equal(np.asarray(offspring[0]), np.asarray(pop[199]))
    steps = []
    for child in np.asarray(offspring[1:]):
        parent = np.argmin(np.abs(np.asarray(pop) - child[None]).sum(1))
        steps.append(child - np.asarray(pop)[parent])
    steps = np.concatenate(steps)
    assert np.all(steps != 0)  # every gene moves
    # the steps' SD is 0.2 (chi-square interval of a sample variance, n = 199 * 19)
    n = steps.size
    lo, hi = stats.chi2.ppf([1e-4, 1 - 1e-4], n - 1) / (n - 1)
    assert lo * 0.04 < np.var(steps, ddof=1) < hi * 0.04
    with pytest.raises(ValueError, match="unknown mutation"):
        paper_ga.PaperGA(10, jnp.zeros(N_GENES), mutation="cauchy")
    with pytest.raises(ValueError, match="paper GA's"):
        EvolutionSetup(strategy="CMA_ES", mutation="gaussian").validate()


@pytest.mark.parametrize("reevaluate", [True, False])
def test_the_elite_keeps_its_fitness_only_when_told_to(reevaluate):
    setup = EvolutionSetup(runs=2, population=6, generations=3, patterns=1, duration=2.0,
                           reevaluate_elite=reevaluate)
    evo = Evolution(setup)
    # a fitness that changes with the generation: a re-evaluated elite scores anew
    evo._evaluate = lambda population, generation: jnp.tanh(population.sum(axis=-1)) + 0.1 * generation
    s1 = evo.init()
    s2 = evo.step(s1)
    elite = np.asarray(s2.population[:, 0])
    best = np.asarray(s1.population)[np.arange(2), np.argmax(np.asarray(s1.fitness), axis=1)]
    np.testing.assert_array_equal(elite, best)
    kept = np.asarray(s1.fitness).max(axis=1)
    anew = np.tanh(best.sum(axis=-1)) + 0.1
    np.testing.assert_allclose(np.asarray(s2.fitness[:, 0]), anew if reevaluate else kept, rtol=1e-6)
    assert not np.allclose(kept, anew)


def test_the_network_without_biases_ignores_its_bias_genes():
    from cdmjax import mechanisms
    from cdmjax.mechanisms.network import network_output, unravel, without_biases
    from cdmjax.mechanisms.table import table_inputs
    g = jax.random.uniform(jax.random.PRNGKey(5), (N_GENES,), minval=-3, maxval=3)
    p = unravel(without_biases(g))["params"]
    assert not np.any(np.asarray(p["hidden"]["bias"])) and not np.any(np.asarray(p["output"]["bias"]))
    np.testing.assert_array_equal(np.asarray(p["hidden"]["kernel"]), np.asarray(unravel(g)["params"]["hidden"]["kernel"]))
    x = table_inputs(5)
    other = g.at[jnp.asarray(np.flatnonzero(np.asarray(without_biases(jnp.ones(N_GENES))) == 0))].add(1.7)
    nb, nb_direct = mechanisms.get("ann_no_bias"), mechanisms.get("ann_no_bias_direct")
    key = jax.random.PRNGKey(0)
    dec = jax.vmap(lambda xi: nb(key, xi, g))(x)
    np.testing.assert_array_equal(dec, jax.vmap(lambda xi: nb(key, xi, other))(x))
    np.testing.assert_array_equal(dec, jax.vmap(lambda xi: nb_direct(key, xi, g))(x))
    np.testing.assert_array_equal(dec, np.asarray(network_output(without_biases(g), x.features()) >= 0.5))
    assert EvolutionSetup(network="ann_no_bias").validate().network == "ann_no_bias"


@pytest.mark.slow  # the options themselves are tested above; this runs them through the command
def test_the_network_without_biases_evolves_end_to_end(tmp_path):
    out = tmp_path / "nb"
    assert evolve.main(TINY_ARGS + ["--generations", "2", "--network", "ann_no_bias", "--keep-elite-fitness",
                                    "--mutation", "gaussian", "--out", str(out)]) == 0
    setup = json.loads((out / "setup.json").read_text())
    assert (setup["network"], setup["mutation"], setup["reevaluate_elite"]) == ("ann_no_bias", "gaussian", False)


def test_genomes_near_a_tie_are_evaluated_again_by_the_direct_network_with_the_fitness_of_both_forms():
    """The fitness kernel runs every genome by its table, then the unsure ones by the
    direct network (two unsure in run 0, one in run 1: one more call of 2 genomes a run);
    F equals the kernel holding both forms (the form chosen per block at run time)."""
    from cdmjax.evolution.loop import evaluation_kernel
    from cdmjax.swarm import devices
    setup = EvolutionSetup(runs=2, population=6, generations=1, patterns=1, duration=10.0).validate()
    evo = Evolution(setup)
    pop = np.array(evo._first(evo.run_keys))
    pop[0, 2], pop[0, 4], pop[1, 1] = crafted_near_ties(np.stack([pop[0, 2], pop[0, 4], pop[1, 1]]), [37, 12, 37])
    assert evo.unsure_genomes(pop).tolist() == [2, 1]
    calls = []
    fallback = evo._fallback_kernel
    generation = devices.put_replicated(np.int32(0))
    evo._fallback_kernel = lambda p, *a: calls.append(np.asarray(p)) or fallback(p, *a) + 10  # marked
    marked = np.asarray(evo._evaluate(devices.put_replicated(pop), generation))
    assert [c.shape for c in calls] == [(2, 2, N_GENES)]
    np.testing.assert_array_equal(calls[0][0], pop[0, [2, 4]])
    np.testing.assert_array_equal(calls[0][1], pop[1, [1, 1]])
    assert sorted(zip(*np.nonzero(marked >= 10))) == [(0, 2), (0, 4), (1, 1)]  # put in place, the rest untouched
    evo._fallback_kernel = fallback
    split = np.asarray(evo._evaluate(devices.put_replicated(pop), generation))
    both = evaluation_kernel(evo.task, evo.config, setup.preset, setup.fresh_environments, evo.execution, "both")
    np.testing.assert_array_equal(split, np.asarray(both(devices.put_replicated(pop), evo.run_keys, generation)))
    assert len(set(split.ravel().round(4))) > 2  # the genomes' fitness differs
