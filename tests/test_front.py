"""The front's problem: rules scored in one kernel call on shared cells, and its objectives."""

import contextlib
from pathlib import Path

import numpy as np
import pytest

from cdmjax import benchmark, mechanisms
from cdmjax.analysis import front
from cdmjax.mechanisms import table


def test_objectives_on_hand_made_runs():
    n = 10
    exit_ = np.zeros((2, 2, 2, n), bool)
    exit_[0] = True  # rule 0 always right
    exit_[1, :, 0, :8] = True  # rule 1: 80 % White, 50 % Black
    exit_[1, :, 1, :5] = True
    t = np.full((2, 2, 2, n), 100.0)
    t[1, 1] = 150.0  # rule 1 half again as slow at the second difficulty
    t[1, 0, 0, :3] = np.nan  # censored runs leave the mean of the others
    ref = np.full((2, 2), 100.0)
    f, v = front.objectives({"exit": exit_, "consensus_time": t}, ref, max_bias=0.03)
    assert f[0].tolist() == [0.0, 1.0] and v[0] == 0.0
    assert f[1, 0] == pytest.approx(1 - 0.65) and f[1, 1] == pytest.approx((1 + 1 + 1.5 + 1.5) / 4)
    assert v[1] == pytest.approx(0.3 - 0.03)
    t[1, 0, 1] = np.nan  # no consensus at all in a cell: the time objective is infinite
    f, _ = front.objectives({"exit": exit_, "consensus_time": t}, ref)
    assert np.isinf(f[1, 1]) and np.isfinite(f[0, 1])
    assert front.colour_bias({"exit": exit_, "consensus_time": t}).tolist() == pytest.approx([0.0, 0.3])


def test_networks_are_selected_on_their_bias_and_reported_within_the_limit():
    """A network's search objectives are error, time and bias (no constraint); the front
    reported is error and time with the bias beyond --max-bias as the violation."""
    from cdmjax.commands import front as front_cli

    f = np.array([[0.1, 1.0, 0.0], [0.05, 1.0, 0.2], [0.3, 0.8, 0.01]])
    rf, rv = front_cli.reported(front_cli.FrontSetup("ann", max_bias=0.03), f, np.zeros(3))
    assert rf.tolist() == f[:, :2].tolist() and rv.tolist() == pytest.approx([0.0, 0.17, 0.0])
    table_f, table_v = np.array([[0.1, 1.0]]), np.array([0.5])
    assert front_cli.reported(front_cli.FrontSetup("table"), table_f, table_v) == (table_f, table_v)


def test_rules_in_one_call_equal_their_benchmark_cells():
    """Each table's runs are the benchmark's runs of its rule in that cell, bit for bit; a
    colour-symmetric table's Black runs are its White runs (paired colours)."""
    task = front.FrontTask(protocol=benchmark.Protocol(settings=4, duration=60.0), difficulties=(0.25, 0.82))
    tables = np.stack([table.rule_table(mechanisms.get(m), 4) for m in ("hc2", "mr")])
    runs = front.evaluate("table", tables, task)
    assert runs["exit"].shape == (2, 2, 2, 4)
    for i, name in enumerate(("hc2", "mr")):
        for d, rho in enumerate(task.difficulties):
            for c, dom in enumerate(task.colours):
                cell = benchmark.run_cell(mechanisms.get(name), rho, dom, task.protocol)
                np.testing.assert_array_equal(runs["exit"][i, d, c], cell["exit"])
                np.testing.assert_array_equal(runs["consensus_time"][i, d, c], cell["consensus_time"])
    np.testing.assert_array_equal(runs["exit"][:, :, 0], runs["exit"][:, :, 1])
    np.testing.assert_array_equal(runs["consensus_time"][:, :, 0], runs["consensus_time"][:, :, 1])


TINY = ["--generations", "2", "--population", "4", "--settings", "2", "--duration", "30", "--difficulties", "0.25,0.82",
        "--benchmark-settings", "0"]


@pytest.mark.parametrize("representation", ["table", pytest.param("ann", marks=pytest.mark.slow)])
def test_the_front_command_end_to_end_resumes_bit_for_bit(tmp_path, representation):
    from cdmjax import io
    from cdmjax.commands import front as front_cli

    args = TINY + ["--representation", representation]
    a, b = tmp_path / "a", tmp_path / "b"
    with_benchmark = [x if x != "0" else "3" for x in args]  # --benchmark-settings 3
    full = with_benchmark[:1] + ["3"] + with_benchmark[2:] + ["--mechanisms", "hc2", "--benchmark-duration", "300"]
    assert front_cli.main(full + ["--out", str(a)]) == 0
    summary = (a / "benchmark" / "summary.csv").read_text()
    cells = sorted((a / "benchmark" / "raw").glob("*/*.npz"))
    cells[0].unlink()  # a benchmark stopped before its last cell: resumed from the stored cells, the same summary
    assert front_cli.main(full + ["--out", str(a), "--resume"]) == 0
    assert sorted((a / "benchmark" / "raw").glob("*/*.npz")) == cells
    assert (a / "benchmark" / "summary.csv").read_text() == summary
    assert front_cli.main(args + ["--out", str(b)]) == 0
    assert front_cli.main(args + ["--out", str(b)]) == 2  # an existing run is not overwritten
    assert front_cli.main(args[:1] + ["3"] + args[2:] + ["--out", str(b), "--resume"]) == 0
    with np.load(a / "checkpoint.npz") as za, np.load(b / "checkpoint.npz") as zb:
        for k in ("genomes", "objectives", "violation", "reference_time", "generation"):
            np.testing.assert_array_equal(za[k], zb[k], err_msg=k)
    log = io.read_csv(b / "log.csv")
    assert [int(r["generation"]) for r in log] == [1, 2, 3]
    rows = io.read_csv(b / "front.csv")
    assert rows and rows == io.read_csv(a / "front.csv")
    with np.load(b / "checkpoint.npz") as z:  # the front's rules are the checkpoint's non-dominated feasible ones
        from cdmjax.evolution import nsga2
        setup = front_cli.FrontSetup(representation)
        assert z["objectives"].shape[1] == (3 if representation == "ann" else 2)  # a network's bias: selected on
        f, v = front_cli.reported(setup, z["objectives"], z["violation"])
        ranks = nsga2.non_dominated_ranks(f, v)
        assert len(rows) == int(((ranks == 0) & (v <= 0)).sum())
        errors = sorted(float(x) for x in f[(ranks == 0) & (v <= 0), 0])
    assert sorted(float(r["error"]) for r in rows) == pytest.approx(errors)
    colours = {k.rsplit("_", 1)[1] for k in rows[0] if k.startswith("E_N_")}
    assert colours == ({"White"} if representation == "table" else {"White", "Black"})
    _check_the_front_benchmark(a / "benchmark", rows)
    for bad in (["--population", "5"], ["--difficulties", "1.5"], ["--representation", "tree"]):
        with pytest.raises(SystemExit) if bad[0] == "--representation" else contextlib.nullcontext():
            assert front_cli.main(bad + ["--out", str(tmp_path / "bad")]) == 2
    assert front_cli.main(TINY + ["--out", str(tmp_path / "none"), "--resume"]) == 2



def _check_the_front_benchmark(bench, rows):
    """The full-protocol stage: every front rule and HC2 on 3 settings of seed 1, HC2 the
    time reference, the paired tests Holm-adjusted, the figure showing the summary."""
    import json

    from cdmjax import io
    summary = {r["rule"]: r for r in io.read_csv(bench / "summary.csv")}
    first = {}
    for r in rows:  # a rule the population holds twice is benchmarked once, under its first name
        first.setdefault(r["genome"], r["rule"])
    rows = [r for r in rows if r["rule"] in first.values()]
    assert set(summary) == set(first.values()) | {"hc2"}
    assert float(summary["hc2"]["relative_time"]) == 1.0
    for r in summary.values():
        e = [float(v) for k, v in r.items() if k.startswith("E_N_")]
        assert float(r["error"]) == pytest.approx(1 - np.mean(e)) and all(x in (0, 1 / 3, 2 / 3, 1) or
                                                                         x == pytest.approx(round(3 * x) / 3) for x in e)
    assert json.loads((bench / "protocol.json").read_text())["seed"] == 1
    paired = io.read_csv(bench / "paired.csv")
    assert {p["reference"] for p in paired} == {"hc2"} and len(paired) == 4 * min(3, len(rows))
    for p in paired:  # Holm never lowers a p-value
        for raw, adj in (("p_exit_mcnemar", "p_exit_holm"), ("p_time_wilcoxon", "p_time_holm")):
            if p[raw] not in ("", "nan"):
                assert float(p[adj]) >= float(p[raw])
    plotted = json.loads((bench / "front.json").read_text())
    hc2 = summary["hc2"]
    e82 = 100 * np.mean([float(hc2["E_N_0.82_White"]), float(hc2["E_N_0.82_Black"])])
    assert any(line["label"] == "HC2" and line["y"] == [pytest.approx(e82)] for line in plotted[1]["lines"])
    text = (bench / "rules.md").read_text()
    assert all(f"## {r['rule']}:" in text for r in rows)


def test_holm_on_a_case_worked_by_hand():
    # p sorted 0.01, 0.02, 0.04 of m = 3: 3 x 0.01, max(0.03, 2 x 0.02), max(0.04, 1 x 0.04); NaN left out
    adj = front.holm([0.04, np.nan, 0.01, 0.02])
    np.testing.assert_allclose(adj[[0, 2, 3]], [0.04, 0.03, 0.04])
    assert np.isnan(adj[1])
    np.testing.assert_allclose(front.holm([0.5, 0.6]), [1.0, 1.0])


def test_differences_from_hc2_name_the_flipped_inputs():
    from cdmjax import mechanisms
    from cdmjax.mechanisms import table
    q = 4
    hc2 = table.rule_table(mechanisms.get("hc2"), q)
    i, j = table.symmetric_pairs(q)[7]
    diff = table.differences(table.flip_pair(hc2, (i, j), q), hc2, q)
    rows = table.input_rows(q)
    assert [d[0] for d in diff] == [rows[i], rows[j]] and all(a != b for _, a, b in diff)
    assert table.input_label((2, 0, 1, 0)) == "Q=2 (0 W), g=W, o=B"


def test_evolved_networks_open_the_first_population_of_networks(tmp_path):
    """--start-from puts the evolutions' best networks in the first places, the rest U[-0.5, 0.5];
    a table run, more networks than the population or a weight beyond the bounds are refused."""
    from cdmjax.commands import front as front_cli
    from cdmjax.evolution.individuals import load_individuals

    evolved = Path(__file__).parent.parent / "docs" / "results" / "evolution"
    seeds = np.array([ind["genome"] for ind in load_individuals(evolved)])
    setup = front_cli.FrontSetup("ann", population=12, start_from=(str(evolved),)).validate()
    pop = front_cli.first_population(setup, np.random.default_rng(0))
    np.testing.assert_array_equal(pop[:len(seeds)], seeds)
    assert pop.shape == (12, len(seeds[0])) and np.abs(pop[len(seeds):]).max() <= front_cli.ANN_INIT
    for bad, msg in ((dict(representation="table", population=12), "needs --representation ann"),
                     (dict(representation="ann", population=8), "more than --population 8")):
        with pytest.raises(ValueError, match=msg):
            front_cli.FrontSetup(start_from=(str(evolved),), **bad).validate()
    assert front_cli.main(["--representation", "table", "--start-from", str(evolved), "--out", str(tmp_path)]) == 2
