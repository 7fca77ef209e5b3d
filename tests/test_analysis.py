import itertools
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from cdmjax.analysis import shap_analysis, tables
from cdmjax.commands import report

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

DATA = Path(__file__).parent / "data" / "small_results"


def test_input_combinations_are_exactly_the_valid_set():
    got = {tuple(r) for r in shap_analysis.input_combinations()}
    expected = set()
    for queue in itertools.chain.from_iterable(itertools.product([0, 1], repeat=k) for k in range(5)):
        k = len(queue)
        w = sum(queue) / k if k else 0.0
        for g, o in itertools.product([0.0, 1.0], repeat=2):
            expected.add((w, k / 4, g, o))
    assert got == expected and len(shap_analysis.input_combinations()) == len(expected) == 60


def test_shap_values_equal_shapley_values_worked_out_from_their_definition():
    """Each feature's value at x: the weighted mean, over the coalitions S of the other
    features, of v(S + i) - v(S), where v(S) is the network's mean output over the
    background (the 60 valid inputs) with the features of S set to x's; 16 coalitions of 4
    features, enumerated here without shap."""
    from itertools import combinations
    from math import factorial

    genome = np.random.default_rng(0).uniform(-3, 3, 19)
    res = shap_analysis.explain_network(genome)
    model, data = shap_analysis.network_model(genome), res["data"]

    def v(x, members):
        z = data.copy()
        z[:, list(members)] = x[list(members)]
        return model(z).mean()

    n = data.shape[1]
    for row in (0, 7, 23, 41, 59):
        x = data[row]
        phi = [sum(factorial(k) * factorial(n - k - 1) / factorial(n) * (v(x, S + (i,)) - v(x, S))
                   for k in range(n) for S in combinations([j for j in range(n) if j != i], k))
               for i in range(n)]
        np.testing.assert_allclose(res["values"][row], phi, atol=1e-9)
    assert np.isclose(res["base_value"], model(data).mean())


def test_ignored_input_gets_zero_importance():
    genome = np.random.default_rng(1).uniform(-3, 3, 19)
    genome[3 + 3 * 3: 3 + 4 * 3] = 0.0  # kernel row of o: the network ignores its previous opinion
    res = shap_analysis.explain_network(genome)
    assert res["importance"]["o"] < 1e-12
    assert np.all(np.abs(res["values"][:, 3]) < 1e-12)
    assert res["importance"]["w+l"] > 0 and res["importance"]["g"] > 0


def test_grouping_sums_w_and_l():
    values = np.array([[0.1, -0.3, 0.2, 0.0], [0.5, 0.25, -0.1, 0.4]])
    g = shap_analysis.group(values)
    np.testing.assert_allclose(g["w+l"], [-0.2, 0.75])
    np.testing.assert_allclose(g["g"], [0.2, -0.1])
    imp = shap_analysis.mean_abs_importance(values)
    assert np.isclose(imp["w+l"], (0.2 + 0.75) / 2)


def test_approaches_group_networks_by_top_feature():
    imp = {"evo0": {"w+l": 0.3, "g": 0.1, "o": 0.0}, "evo1": {"w+l": 0.1, "g": 0.2, "o": 0.05},
           "evo2": {"w+l": 0.4, "g": 0.1, "o": 0.1}}
    assert shap_analysis.approaches(imp) == {"w+l": ["evo0", "evo2"], "g": ["evo1"], "o": []}


def test_input_histogram_counts_only_decisions():
    decided = np.array([[True, False], [False, True]])
    inputs = np.array([[[1, 1, 1, 0], [0.5, 0.5, 0, 0]], [[0, 0, 0, 0], [1, 1, 1, 1]]], float)
    h = shap_analysis.input_histogram(decided, inputs)
    assert h["w"] == {1.0: 2} and h["o"] == {0.0: 1, 1.0: 1}


def test_report_redraws_tables_and_figures_from_stored_results(tmp_path):
    assert report.main(["--results", str(DATA), "--out", str(tmp_path)]) == 0
    for name in ("table1.md", "table1.tex", "fig3.png", "fig3.pdf", "fig4.png", "fig4.pdf",
                 "fig5.png", "fig5.pdf", "fig6.png", "fig6.pdf"):
        assert (tmp_path / name).stat().st_size > 0, name
    md = (tmp_path / "table1.md").read_text()
    assert "| White | EVO |" in md and "| Black | MR |" in md
    assert "\\begin{tabular}" in (tmp_path / "table1.tex").read_text()
    assert report.main(["--results", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")]) == 2


def _by_label(rows):
    """{(tick label, dominant, rho): summary row}, the labels as the figures write them."""
    return {(tables.LABEL.get(r["mechanism"], r["mechanism"]), r["dominant"], float(r["rho"])): r for r in rows}


def _nan_or(v):
    return None if v is None or np.isnan(v) else pytest.approx(v, rel=1e-9, abs=1e-9)


def test_the_report_figures_show_the_numbers_of_the_results_they_come_from(tmp_path):
    """Each figure's JSON (read back from what matplotlib drew) against summary.csv and shap.csv."""
    import json

    assert report.main(["--results", str(DATA), "--out", str(tmp_path)]) == 0
    rows = read_csv(DATA / "summary.csv")
    by = _by_label(rows)
    rhos = sorted({float(r["rho"]) for r in rows})
    fig6 = json.loads((tmp_path / "fig6.json").read_text())
    for j, rho in enumerate(rhos):  # top row E_N in %, bottom row T_N in s
        for panel, key, scale in ((fig6[j], "exit_probability", 100.0),
                                  (fig6[len(rhos) + j], "mean_consensus_time", 1.0)):
            for series in panel["bars"]:
                dom = series["label"].split("-")[0]
                expected = [_nan_or(scale * float(by[lab, dom, rho][key])) if (lab, dom, rho) in by else None
                            for lab in panel["xticks"]]
                assert series["values"] == expected, (rho, key, dom)
            assert {s["label"] for s in panel["bars"]} == {"White-dominant", "Black-dominant"}
    fig3 = json.loads((tmp_path / "fig3.json").read_text())
    for i, rho in enumerate(rhos):
        t_panel, e_panel = fig3[2 * i], fig3[2 * i + 1]
        for panel, key, scale in ((t_panel, "mean_consensus_time", 1.0), (e_panel, "exit_probability", 100.0)):
            for series in panel["bars"]:
                dom = series["label"].split("-")[0]
                assert series["values"] == [_nan_or(scale * float(by[f"evo{t.split()[1]}", dom, rho][key]))
                                            for t in panel["xticks"]]
        for panel, name, key, scale, best, label in ((t_panel, "MR", "mean_consensus_time", 1.0, min, "MR speed"),
                                                     (e_panel, "VM", "exit_probability", 100.0, max, "VM accuracy")):
            ref = [scale * float(by[name, d, rho][key]) for d in ("White", "Black") if (name, d, rho) in by]
            drawn = [line["y"][0] for line in panel["lines"] if line["label"] == label]
            assert drawn == ([pytest.approx(best(ref))] if ref else []), label
    shap = {(r["network"], r["feature"]): float(r["mean_abs_shap"]) for r in read_csv(DATA / "shap.csv")}
    fig4 = json.loads((tmp_path / "fig4.json").read_text())
    nets = list(dict.fromkeys(n for n, _ in shap))
    assert [p["title"] for p in fig4] == [n.replace("evo", "run ") for n in nets]
    names = {"$w(t)+l(t)$": "w+l", "$g(t)$": "g", "$o(t-1)$": "o"}
    for panel, net in zip(fig4, nets):
        (bars,) = panel["bars"]
        assert bars["values"] == [pytest.approx(shap[net, names[t]]) for t in panel["yticks"]]


def test_table1_orders_rows_like_the_paper():
    rows = [dict(mechanism=m, dominant=d, rho=0.25, mean_consensus_time=50.0, exit_probability=1.0,
                 consensus_fraction=0.75) for m in ("hc2", "vm", "EVO", "mr", "hc1", "evo0") for d in ("White", "Black")]
    md = tables.table1_markdown(rows).splitlines()
    assert [l.split("|")[2].strip() for l in md[2:7]] == ["VM", "MR", "EVO", "HC1", "HC2"]
    assert md[2].startswith("| Black")
    # the censoring is in the table: T_N, E_N and C_N, the fraction of runs behind T_N
    assert "C_N (rho*=0.25)" in md[0] and md[2].split("|")[3:6] == [" 50.0 s ", " 100.0 % ", " 75.0 % "]
    tex = tables.table1_latex(rows)
    assert "$C_N$" in tex and "75.0~\\%" in tex


def _sig(z):
    return 1.0 / (1.0 + np.exp(-z))


def test_three_player_shapley_values_worked_out_by_hand():
    data = shap_analysis.input_combinations()
    w, l, g, o = data.T
    # f = g * o over the valid inputs (g, o independent and uniform): v() = 1/4, v(g) = g/2,
    # v(o) = o/2, v(g, o) = g o; w+l is a dummy player, so at g = o = 1 the two-player
    # formula gives phi_g = 1/2 (v(g) - v()) + 1/2 (v(g, o) - v(o)) = 1/8 + 1/4 = 3/8.
    phi, base = shap_analysis.shapley_players(lambda x: x[:, 2] * x[:, 3], data)
    assert base == 0.25
    both = (g == 1) & (o == 1)
    np.testing.assert_allclose(phi[both], [[0.0, 0.375, 0.375]] * int(both.sum()), atol=1e-12)
    neither = (g == 0) & (o == 0)
    np.testing.assert_allclose(phi[neither], [[0.0, -0.125, -0.125]] * int(neither.sum()), atol=1e-12)
    # f = w: the (w, l) player takes w minus the mean w of the 15 valid (w, l) pairs, 7/15
    phi, base = shap_analysis.shapley_players(lambda x: x[:, 0], data)
    assert np.isclose(base, 7 / 15)
    np.testing.assert_allclose(phi[:, 0], w - 7 / 15, atol=1e-12)
    np.testing.assert_allclose(phi[:, 1:], 0.0, atol=1e-12)


def test_three_player_shap_of_a_network_that_reads_only_the_ground():
    genome = np.zeros(19)
    genome[3 + 2 * 3] = 2.0  # hidden kernel (g -> h0)
    genome[16] = 3.0  # output kernel (h0 -> out); all biases 0
    f0, f1 = _sig(3.0 * 0.5), _sig(3.0 * _sig(2.0))  # outputs for g = 0 and g = 1
    res = shap_analysis.explain_network(genome)
    g = res["data"][:, 2]
    np.testing.assert_allclose(res["values3"][:, 1], np.where(g == 1, 1, -1) * (f1 - f0) / 2, atol=1e-7)
    np.testing.assert_allclose(res["values3"][:, [0, 2]], 0.0, atol=1e-7)
    assert np.isclose(res["base_value3"], (f0 + f1) / 2)
    assert res["top3"] == "g" and np.isclose(res["importance3"]["g"], (f1 - f0) / 2)
    # efficiency on a random network
    genome = np.random.default_rng(3).uniform(-3, 3, 19)
    res = shap_analysis.explain_network(genome)
    f = shap_analysis.network_model(genome)(res["data"])
    np.testing.assert_allclose(res["values3"].sum(1), f - f.mean(), atol=1e-9)


def test_approach_counts_mark_close_calls_undecided():
    imp = {"evo0": {"w+l": 0.30, "g": 0.29, "o": 0.0}, "evo1": {"w+l": 0.1, "g": 0.2, "o": 0.05}}
    assert np.isclose(shap_analysis.margin(imp["evo0"]), 1 / 30)
    by_argmax, decided = shap_analysis.approach_counts(imp)
    assert by_argmax == {"w+l": ["evo0"], "g": ["evo1"], "o": []}
    assert decided == {"w+l": [], "g": ["evo1"], "o": [], "undecided": ["evo0"]}


def test_the_papers_approach_counts_under_given_shares():
    # shares 0.8 / 0.1 / 0.1: P(7, 2, 1) = 10! / (7! 2! 1!) 0.8^7 0.1^2 0.1 = 360 * 0.8^7 / 1000
    imp = {f"evo{i}": {"w+l": 1.0, "g": 0.5, "o": 0.1} for i in range(8)}
    imp["evo8"], imp["evo9"] = {"w+l": 0.1, "g": 0.5, "o": 0.1}, {"w+l": 0.1, "g": 0.2, "o": 0.5}
    r = shap_analysis.paper_approaches_probability(imp)
    assert r["shares"] == {"w+l": 0.8, "g": 0.1, "o": 0.1}
    assert r["pmf"] == pytest.approx(360 * 0.8 ** 7 / 1000)
    # the test's p: (8, 1, 1) is the only count more likely than (7, 2, 1) among those with w+l >= 7, ...
    from scipy import stats
    every = [(a, b, 10 - a - b) for a in range(11) for b in range(11 - a)]
    probs = np.array([stats.multinomial.pmf(c, 10, [0.8, 0.1, 0.1]) for c in every])
    assert r["p"] == pytest.approx(probs[probs <= r["pmf"] * (1 + 1e-9)].sum())
    assert 0 < r["pmf"] < r["p"] < 1


def test_analyze_writes_both_shap_reports(tmp_path):
    from cdmjax.evolution.individuals import save_individuals
    from cdmjax.commands import analyze

    g_only = np.zeros(19)
    g_only[3 + 2 * 3], g_only[16] = 2.0, 3.0
    rnd = np.random.default_rng(5).uniform(-3, 3, 19)
    save_individuals(tmp_path / "best.json", [dict(run=0, fitness=1.0, genome=g_only),
                                              dict(run=1, fitness=0.5, genome=rnd)])
    out = tmp_path / "a"
    assert analyze.main(["--evolved", str(tmp_path / "best.json"), "--duration", "20", "--out", str(out)]) == 0
    for name in ("shap.csv", "shap_values.csv", "shap3.csv", "shap3_values.csv", "inputs.csv", "approaches.md",
                 "symmetry.csv",
                 "fig4.png", "fig4_players.png", "fig5.png"):
        assert (out / name).stat().st_size > 0, name
    shap3 = {(r["network"], r["feature"]): float(r["mean_abs_shap"]) for r in read_csv(out / "shap3.csv")}
    assert shap3["evo0", "w+l"] < 1e-9 and shap3["evo0", "o"] < 1e-9 and shap3["evo0", "g"] > 0.05
    md = (out / "approaches.md").read_text()
    assert "| evo0 | g | 100.0% | g | 100.0% |" in md
    assert md.count("ground sensor (g) first:") == 2 and "undecided" in md
    assert len(read_csv(out / "shap3_values.csv")) == 2 * 60
    sym = read_csv(out / "symmetry.csv")[0]  # the ground-only network answers White to every input
    assert (sym["inputs"], sym["lean_white"], sym["lean_black"]) == ("56", "56", "0")
    assert analyze.main(["--evolved", str(tmp_path / "none.json"), "--out", str(tmp_path / "b")]) == 2
    # two evolutions (no stored setups, so tagged by position): named by replicate, counted per replicate
    save_individuals(tmp_path / "two.json", [dict(run=0, fitness=1.0, genome=g_only)])
    assert analyze.main(["--evolved", str(tmp_path / "best.json"), "--evolved", str(tmp_path / "two.json"),
                         "--duration", "20", "--out", str(tmp_path / "c")]) == 0
    md = (tmp_path / "c" / "approaches.md").read_text()
    assert "| e0-evo0 | g |" in md and "| e1-evo0 | g |" in md
    assert "| e1 | 1 | 0 | 1 | 0 | 0 |" in md and "| all | 3 |" in md
    assert {r["network"] for r in read_csv(tmp_path / "c" / "shap.csv")} == {"e0-evo0", "e0-evo1", "e1-evo0"}


def read_csv(path):
    from cdmjax import io
    return io.read_csv(path)


def _hand_made_cells(rho=0.52):
    rng = np.random.default_rng(0)
    n = 200

    def cell(mean_t, e_n):
        t = rng.normal(mean_t, 10.0, n)
        return {"consensus_time": t, "exit": np.arange(n) < round(e_n * n)}

    cells = {}
    for dom, e_evo1 in (("White", 1.0), ("Black", 0.5)):
        cells[("vm", dom, rho)] = cell(100.0, 0.9)
        cells[("mr", dom, rho)] = cell(80.0, 0.8)
        cells[("evo0", dom, rho)] = cell(50.0, 1.0 if dom == "White" else 0.95)
        cells[("evo1", dom, rho)] = cell(80.0, e_evo1)
    cells[("mr", "White", rho)]["consensus_time"][:5] = np.nan  # censored runs are not in T_N
    return cells


def test_evolved_vs_rules_counts_the_papers_claims():
    from cdmjax.analysis import evolved

    cells = _hand_made_cells()
    (row,) = evolved.difficulty_rows(cells)
    assert row["networks"] == 2 and row["more_accurate_both_colours"] == 1 and row["at_100_both_colours"] == 0
    assert (row["faster_than_mr_White"], row["faster_than_mr_Black"], row["faster_than_mr_both"]) == (1, 1, 1)
    assert (row["faster_than_vm_White"], row["faster_than_vm_Black"], row["faster_than_vm_both"]) == (2, 2, 2)
    assert row["paper_more_accurate"] == 7 and row["paper_faster_than_mr"] == 2
    # one success in two networks; at the paper's rate 0.7: P(X <= 1) = 1 - 0.7^2
    assert row["p_at_most_ours_at_paper_rate"] == pytest.approx(1 - 0.49)
    assert (row["more_accurate_boot_lo"], row["more_accurate_boot_hi"]) == (0, 2)
    per = {(r["network"], r["dominant"]): r for r in evolved.network_rows(cells)}
    assert per["evo1", "Black"]["colour_bias"] == 0.5 and per["evo1", "Black"]["E_N"] == 0.5
    assert not per["evo1", "White"]["faster_than_mr"] and per["evo0", "Black"]["p_vs_mr"] < 1e-10
    # a network exactly as accurate as the best baseline is not "more accurate"
    cells[("evo0", "Black", 0.52)]["exit"] = cells[("vm", "Black", 0.52)]["exit"].copy()
    assert evolved.difficulty_rows(cells)[0]["more_accurate_both_colours"] == 0


def test_report_writes_the_evolved_table_from_saved_runs(tmp_path, capsys):
    import shutil

    from cdmjax import io
    from cdmjax.analysis import evolved

    cells = _hand_made_cells()
    runs = [dict(mechanism=m, dominant=d, rho=rho, setting=j, consensus_time=float(c["consensus_time"][j]),
                 exit=int(c["exit"][j])) for (m, d, rho), c in cells.items() for j in range(len(c["exit"]))]
    res = tmp_path / "res"
    io.atomic_write_csv(res / "runs.csv.gz", runs)
    shutil.copy(DATA / "summary.csv", res / "summary.csv")
    back = evolved.cells_from_runs(io.read_csv(res / "runs.csv.gz"))
    np.testing.assert_allclose(back[("mr", "White", 0.52)]["consensus_time"],
                               cells[("mr", "White", 0.52)]["consensus_time"], rtol=1e-6)
    assert report.main(["--results", str(res), "--out", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "evolved_vs_rules.md").read_text()
    assert "| 0.52 | 2 | 1 (7) | 0 (--) | 1 / 1; 1 (2) | 2 / 2; 2 (--) |" in md
    assert len(io.read_csv(tmp_path / "out" / "evolved_networks.csv")) == 4
    # the claims are printed too, the counts those of the table above
    printed = capsys.readouterr().out
    assert "| 0.52 | all | 2 | 1 (0.50 [" in printed and "| 0.52 | more accurate than VM and MR | 0.50 | 7 |" in printed
    # with an analysis' approaches.md among the results: copied and its counts printed
    (res / "analysis").mkdir()
    (res / "analysis" / "approaches.md").write_text("# x\n\n## Paper grouping (w and l)\n\n- w+l first: 2 of 2\n")
    assert report.main(["--results", str(res), "--out", str(tmp_path / "out2")]) == 0
    assert "- w+l first: 2 of 2" in capsys.readouterr().out
    assert (tmp_path / "out2" / "approaches.md").exists()


def test_colour_asymmetry_of_rules_written_as_models():
    data = shap_analysis.input_combinations()
    mr_like = lambda x: (x[:, 0] > 0.5) | ((x[:, 0] == 0.5) & (x[:, 3] == 1))  # noqa: E731  ties keep o
    res = shap_analysis.colour_asymmetry(lambda x: mr_like(x).astype(float), data)
    assert res["inputs"] == 56 and res["lean_white"] == 0 and res["lean_black"] == 0
    hc1 = lambda x: (0.75 * x[:, 0] + 0.25 * x[:, 2] >= 0.5).astype(float)  # noqa: E731
    res = shap_analysis.colour_asymmetry(hc1, data)
    # HC1 leans White exactly where 0.75 w + 0.25 g = 0.5 (its >= breaks that tie for White):
    # (w, g) = (2/3, 0) and (1/3, 1), at l = 3/4, for both o
    w, g = res["white_inputs"][:, 0], res["white_inputs"][:, 2]
    assert res["lean_black"] == 0 and res["lean_white"] == 4
    assert sorted(zip(np.round(w, 3), g)) == [(0.333, 1.0), (0.333, 1.0), (0.667, 0.0), (0.667, 0.0)]


def test_bias_vs_asymmetry_correlates_lean_with_signed_bias():
    from cdmjax.analysis import evolved

    cells = {}
    n = 100
    for k, (e_w, e_b) in enumerate([(1.0, 0.2), (0.9, 0.5), (0.6, 0.6), (0.3, 0.9)]):
        for dom, e in (("White", e_w), ("Black", e_b)):
            cells[(f"evo{k}", dom, 0.82)] = {"consensus_time": np.full(n, 50.0), "exit": np.arange(n) < e * n}
    sym = [dict(network=f"evo{k}", lean_white=lw, lean_black=lb) for k, (lw, lb) in enumerate([(8, 0), (4, 0), (2, 2),
                                                                                            (0, 6)])]
    rows, corr = evolved.bias_vs_asymmetry(cells, sym)
    assert [r["lean"] for r in rows] == [8, 4, 0, -6]
    assert rows[0]["signed_bias_0.82"] == pytest.approx(0.8)
    assert corr[0]["spearman"] == pytest.approx(1.0) and corr[0]["networks"] == 4
    md = evolved.bias_markdown(rows, corr)
    assert "| evo3 | -6 | -60.0 pt |" in md


def test_target_rows_on_hand_made_cells():
    from cdmjax.analysis import target
    t = lambda v, n=10: np.full(n, v, float)  # noqa: E731
    hc2 = dict(consensus_time=t(50.0), exit=np.ones(10, bool))
    short = np.ones(10, bool)
    short[0] = False  # 90 %: 10 points below HC2
    cells = {("hc2", "White", 0.52): hc2, ("hc2", "Black", 0.52): hc2,
             ("evo0", "White", 0.52): dict(consensus_time=t(54.0), exit=short),
             ("evo0", "Black", 0.52): dict(consensus_time=t(56.0), exit=np.ones(10, bool)),
             ("evo1", "White", 0.52): hc2, ("evo1", "Black", 0.52): hc2}
    rows = target.rows(cells)
    assert [(r["network"], r["dominant"]) for r in rows] == [("evo0", "White"), ("evo0", "Black"),
                                                             ("evo1", "White"), ("evo1", "Black")]
    w, b = rows[0], rows[1]
    assert not w["accurate_enough"] and b["accurate_enough"]
    assert w["fast_enough"] and not b["fast_enough"]  # 1.08 and 1.12 x HC2's T_N
    assert w["colour_bias"] == pytest.approx(0.1) and not w["unbiased_enough"]
    summary = {s["network"]: s for s in target.network_summary(rows)}
    assert summary["evo0"]["worst_E_N_shortfall"] == pytest.approx(0.1) and not summary["evo0"]["met"]
    assert summary["evo0"]["worst_T_N_ratio"] == pytest.approx(1.12) and summary["evo0"]["accurate_cells"] == 1
    # evo1 equals HC2 at 0.52 but has no hard cells: the target also asks for significance there
    assert summary["evo1"]["worst_colour_bias"] == 0 and not summary["evo1"]["met"]
    assert "| evo1 | 2 / 2 | 2 / 2 | 1 / 1 | no |" in target.markdown(rows)
    # evo2: as HC2 at 0.52, always right at 0.67 and 0.82 where HC2 is right in half of 40 runs:
    # 20 discordant pairs each, McNemar p = 2 * 0.5^20, Holm x 4: significant in all four hard cells
    half = np.arange(40) % 2 == 0
    hard = {("hc2", d, r): dict(consensus_time=t(50.0, 40), exit=half) for d in ("White", "Black") for r in (0.67, 0.82)}
    hard.update({("evo2", d, r): dict(consensus_time=t(50.0, 40), exit=np.ones(40, bool))
                 for d in ("White", "Black") for r in (0.67, 0.82)})
    hard.update({("evo2", d, 0.52): hc2 for d in ("White", "Black")})
    rows2 = target.rows({**cells, **hard})
    s2 = {s["network"]: s for s in target.network_summary(rows2)}
    assert s2["evo2"]["significantly_above_on_hard"] and s2["evo2"]["met"]
    assert target.holm([2 * 0.5 ** 20] * 4) == pytest.approx([8 * 0.5 ** 20] * 4)
    # the front's rows apply the same definition
    from cdmjax.analysis import front
    f = {r["rule"]: r for r in front.target_rows({**cells, **hard}, ["evo2"], (0.52, 0.67, 0.82))}
    assert f["evo2"]["meets_target"] and f["evo2"]["significantly_above_on_hard"]


def _exit_cells(exits: dict, rho=0.52):
    """cells of hand-made exits {mechanism: array}, the same in both colours."""
    return {(m, d, rho): dict(exit=np.asarray(e, bool), consensus_time=np.full(len(e), 50.0))
            for m, e in exits.items() for d in ("White", "Black")}


def test_the_two_level_bootstrap_on_closed_forms():
    from cdmjax.analysis.evolved import claims_two_level

    n = 100
    every, never = np.ones(n), np.zeros(n)
    half = np.arange(n) % 2
    # every network always right, the baselines never: the share is 1 in every draw
    r = claims_two_level(_exit_cells({"evo0": every, "evo1": every, "vm": never, "mr": never}), 0.52)
    assert r["networks"] == 2
    assert (r["more_accurate"]["rate"], r["more_accurate"]["rate_lo"], r["more_accurate"]["rate_hi"]) == (1.0, 1.0, 1.0)
    assert r["at_100"]["count"] == 2 and r["at_100"]["rate_lo"] == 1.0
    # all times tied at 50 s: no Mann-Whitney test can say faster, in the point estimate or any draw
    assert r["faster_than_mr"]["count"] == 0 and r["faster_than_mr"]["rate_hi"] == 0.0
    # one network always right, one never, baselines at 50 %: the settings' draws cannot change who
    # beats the baselines (P = 2^-100), so the share's draws are Binomial(2, 1/2) / 2 over the networks
    cells = _exit_cells({"evo0": every, "evo1": never, "vm": half, "mr": half})
    r = claims_two_level(cells, 0.52, draws=4000)["more_accurate"]
    assert r["rate"] == 0.5 and (r["rate_lo"], r["rate_hi"]) == (0.0, 1.0)
    # only the settings are noisy: one network a little above the baselines on 100 settings
    # (55 % against 50 %) is above them in some draws and not in others
    edge = (np.arange(n) % 20) < 11
    r = claims_two_level(_exit_cells({"evo0": edge, "vm": half, "mr": half}), 0.52, draws=2000)["more_accurate"]
    assert r["rate"] == 1.0 and r["rate_lo"] == 0.0 and r["rate_hi"] == 1.0


def test_the_speed_claims_in_the_two_level_bootstrap():
    from cdmjax.analysis.evolved import claims_two_level

    n = 200
    rng = np.random.default_rng(0)
    cells = _exit_cells({"evo0": np.ones(n), "evo1": np.ones(n), "vm": np.ones(n), "mr": np.ones(n)})
    for d in ("White", "Black"):
        cells["evo0", d, 0.52]["consensus_time"] = 20 + rng.uniform(0, 5, n)   # far faster than both
        cells["evo1", d, 0.52]["consensus_time"] = 80 + rng.uniform(0, 5, n)   # far slower than both
        cells["vm", d, 0.52]["consensus_time"] = 60 + rng.uniform(0, 5, n)
        cells["mr", d, 0.52]["consensus_time"] = 50 + rng.uniform(0, 5, n)
    cells["evo1", "Black", 0.52]["consensus_time"][:] = np.nan  # never a consensus: no test, not faster
    r = claims_two_level(cells, 0.52, draws=2000)
    for claim in ("faster_than_mr", "faster_than_vm"):
        # one of two networks is faster in every settings draw: the share's draws are Binomial(2, 1/2) / 2
        assert r[claim]["count"] == 1 and r[claim]["rate"] == 0.5
        assert (r[claim]["rate_lo"], r[claim]["rate_hi"]) == (0.0, 1.0)


def test_the_vectorised_mann_whitney_is_scipys_asymptotic_test():
    from cdmjax.analysis.evolved import mann_whitney_p

    rng = np.random.default_rng(1)
    a = np.round(rng.exponential(50, (5, 300)), 0)  # rounded: many ties, as consensus times at dt
    b = np.round(rng.exponential(55, (5, 280)), 0)
    a[0, :40] = np.nan
    b[1, :] = np.nan  # an empty side
    got = mann_whitney_p(a, b)
    for i in range(5):
        x, y = a[i][~np.isnan(a[i])], b[i][~np.isnan(b[i])]
        if y.size == 0:
            assert np.isnan(got[i])
            continue
        want = stats.mannwhitneyu(x, y, alternative="two-sided", method="asymptotic").pvalue
        assert got[i] == pytest.approx(want, rel=1e-9)
    assert np.isnan(mann_whitney_p(np.full((1, 5), 3.0), np.full((1, 4), 3.0))[0])  # every value tied


def test_networks_needed_is_the_smallest_count_with_the_power():
    from cdmjax.analysis.evolved import networks_needed

    def power(n, rate, paper):  # the exact one-sided test's power, by enumerating its rejection region
        if rate < paper:
            region = [k for k in range(n + 1) if stats.binom.cdf(k, n, paper) <= 0.05]
            return stats.binom.cdf(max(region), n, rate) if region else 0.0
        region = [k for k in range(n + 1) if stats.binom.sf(k - 1, n, paper) <= 0.05]
        return stats.binom.sf(min(region) - 1, n, rate) if region else 0.0

    for rate, paper in ((0.3, 0.7), (0.45, 0.6), (0.9, 0.7), (0.0, 0.7)):
        n = networks_needed(rate, paper)
        assert power(n, rate, paper) >= 0.8 > power(n - 1, rate, paper), (rate, paper)
    assert networks_needed(0.0, 0.7) == 3  # 0.3^3 = 0.027 <= 0.05: three failures reject 0.7
    assert networks_needed(0.5, 0.5) is None


def test_a_tie_at_100_percent_counts_as_more_accurate_in_every_draw():
    """At the ceiling a strict comparison would count no network in draws where a baseline
    reaches 100 % too (the [0, 1] interval of the 0.25 column): a tie at 100 % is met."""
    from cdmjax.analysis.evolved import claims_two_level, difficulty_rows

    n = 100
    every = np.ones(n)
    almost = np.r_[np.zeros(1), np.ones(n - 1)]  # VM at 99 %: 100 % in the draws that miss its one failure
    cells = _exit_cells({"evo0": every, "evo1": every, "vm": almost, "mr": almost}, rho=0.25)
    r = claims_two_level(cells, 0.25, draws=500)["more_accurate"]
    assert (r["count"], r["rate_lo"], r["rate_hi"]) == (2, 1.0, 1.0)
    assert difficulty_rows(cells)[0]["more_accurate_both_colours"] == 2
    # a network below a baseline at 100 % still fails
    cells = _exit_cells({"evo0": almost, "vm": every, "mr": every}, rho=0.25)
    assert difficulty_rows(cells)[0]["more_accurate_both_colours"] == 0


def test_the_papers_count_probability_is_predictive():
    """Four networks, two always right and two never, baselines at 50 %: the pooled share's
    draws are Binomial(4, 1/2) / 4, so the predictive P(at least 7 of 10) averages the
    binomial tail over those shares, where the plugged-in share 1/2 gives 176/1024."""
    from cdmjax.analysis.evolved import replicate_rows

    n = 100
    every, never, half = np.ones(n), np.zeros(n), np.arange(n) % 2
    exits = {"s0-evo0": every, "s0-evo1": never, "s1-evo0": every, "s1-evo1": never, "vm": half, "mr": half}
    cells = {**_exit_cells(exits, rho=0.52), **_exit_cells(exits, rho=0.67)}  # two difficulties in one call
    rows = replicate_rows(cells, draws=4000)
    assert {r["rho"] for r in rows} == {0.52, 0.67}
    pooled = next(r for r in rows if r["replicate"] == "pooled" and r["claim"] == "more_accurate")
    assert pooled["paper_count"] == 7 and pooled["paper_tail"] == ">="
    assert pooled["p_paper_tail_plugged_in"] == pytest.approx(176 / 1024)
    from scipy import stats
    expected = sum(stats.binom.pmf(k, 4, 0.5) * stats.binom.sf(6, 10, k / 4) for k in range(5))
    assert pooled["p_paper_tail"] == pytest.approx(expected, abs=0.02)


def test_the_shap_model_of_every_kind_of_network_is_its_output(monkeypatch):
    """network_model: the paper's network in numpy as its flax module; the no-bias network
    without its bias genes; ann_hidden3 (the paper's architecture, registered) and a
    registered module through the module itself."""
    import jax.numpy as jnp

    from cdmjax import mechanisms
    from cdmjax.mechanisms import networks
    from cdmjax.mechanisms.network import DecisionNetwork, unravel, without_biases
    monkeypatch.syspath_prepend(str(Path(__file__).parent))
    import custom_network

    x = np.array([[w, l, g, o] for w in (0, 0.5, 1) for l in (0.25, 1) for g in (0, 1) for o in (0, 1)], np.float32)
    genome = np.random.default_rng(3).normal(size=19).astype(np.float32) * 2
    flax_out = lambda g: np.asarray(DecisionNetwork().apply(unravel(jnp.asarray(g)), jnp.asarray(x))).reshape(-1)  # noqa: E731
    np.testing.assert_allclose(shap_analysis.network_model(genome)(x), flax_out(genome), atol=1e-6)
    no_bias = shap_analysis.network_model(genome, "ann_no_bias")(x)
    np.testing.assert_allclose(no_bias, flax_out(without_biases(jnp.asarray(genome))), atol=1e-6)
    assert np.abs(no_bias - flax_out(genome)).max() > 1e-3  # the biases mattered
    np.testing.assert_allclose(shap_analysis.network_model(genome, "ann_hidden3")(x), flax_out(genome), atol=1e-6)
    mechanisms.register_network("test_perceptron_shap", custom_network.Perceptron(), overwrite=True)
    size = networks.genome_size("test_perceptron_shap")
    small = np.random.default_rng(4).normal(size=size).astype(np.float32)
    want = np.asarray(networks.network("test_perceptron_shap").output(jnp.asarray(small), jnp.asarray(x))).ravel()
    np.testing.assert_allclose(shap_analysis.network_model(small, "test_perceptron_shap_direct")(x), want, atol=1e-6)
    with pytest.raises(ValueError, match="not a registered network"):
        shap_analysis.network_model(small, "no_such_network")
