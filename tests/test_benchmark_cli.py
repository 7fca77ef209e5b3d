import csv
import os

import numpy as np
import pytest

from cdmjax import io, metrics
from cdmjax.commands import benchmark

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

SMALL = ["--mechanisms", "vm,hc1", "--difficulties", "0.25", "--settings", "6", "--duration", "60"]


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


@pytest.mark.heavy
def test_benchmark_writes_every_output_and_resumes(tmp_path):
    out = tmp_path / "b"
    assert benchmark.main(SMALL + ["--out", str(out)]) == 0
    for name in ("summary.csv", "table1.md", "table1.tex", "mannwhitney.csv", "runs.csv.gz", "fig6.png", "fig6.pdf"):
        assert (out / name).exists(), name
    rows = read(out / "summary.csv")
    assert {"mechanism", "dominant", "rho", "settings", "mean_consensus_time", "exit_probability"} <= set(rows[0])
    assert {(r["mechanism"], r["dominant"]) for r in rows} == {(m, d) for m in ("vm", "hc1") for d in ("White", "Black")}
    for r in rows:
        assert 0.0 <= float(r["exit_probability"]) <= 1.0 and int(r["settings"]) == 6
    assert len(io.read_csv(out / "runs.csv.gz")) == 4 * 6
    # a re-run skips finished cells (files untouched) and gives the same table
    cell = out / "raw" / "vm_rho0.25_White.npz"
    mtime = os.stat(cell).st_mtime_ns
    table = (out / "table1.md").read_text()
    assert benchmark.main(SMALL + ["--out", str(out)]) == 0
    assert os.stat(cell).st_mtime_ns == mtime
    assert (out / "table1.md").read_text() == table
    # same seed elsewhere: the same numbers; another protocol in the same folder: refused
    other = tmp_path / "c"
    assert benchmark.main(SMALL + ["--out", str(other), "--batch-size", "4"]) == 0
    assert read(other / "summary.csv") == rows
    assert benchmark.main(SMALL[:-2] + ["--duration", "30", "--out", str(out)]) == 2


@pytest.mark.parametrize("bad", [["--mechanisms", "vm,oracle"], ["--difficulties", "0.25,1.2"],
                                 ["--difficulties", "0"], ["--duration", "-1"], ["--settings", "0"],
                                 ["--evolved", "/nonexistent/folder"], ["--dominants", "Grey"]])
def test_bad_input_fails_before_compute(tmp_path, bad, capsys):
    assert benchmark.main(bad + ["--out", str(tmp_path / "x")]) == 2
    assert "error:" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_mann_whitney_and_summaries():
    a = np.array([1.0, 2.0, 3.0, np.nan])
    s = metrics.summarize(a, np.array([1, 1, 0, 0]))
    assert s["mean_consensus_time"] == 2.0 and s["exit_probability"] == 0.5 and s["consensus_fraction"] == 0.75
    u, p = metrics.mann_whitney(np.arange(30.0), np.arange(30.0) + 100)
    assert p < 1e-6
    u, p = metrics.mann_whitney(np.ones(5), np.ones(5))
    assert p == 1.0
    rows = metrics.pairwise_tests({("vm", "White", 0.25): {"consensus_time": np.arange(10.0), "exit": np.ones(10)},
                                   ("mr", "White", 0.25): {"consensus_time": np.arange(10.0) + 50, "exit": np.ones(10)}})
    ct = [r for r in rows if r["metric"] == "consensus_time"][0]
    assert ct["a"] == "vm" and ct["b"] == "mr" and ct["significant"]


def test_exit_and_paired_tests_on_hand_made_samples():
    ten, none = np.ones(10, bool), np.zeros(10, bool)
    assert metrics.fisher_exact(ten, none)[1] == pytest.approx(2 / 184756)  # 2 / C(20, 10)
    assert metrics.mcnemar_exact(ten, none) == (10.0, pytest.approx(2 / 2**10))
    assert np.isnan(metrics.mcnemar_exact(ten, ten)[1])
    w, p, pairs = metrics.wilcoxon_paired(np.arange(10.0) + 1, np.arange(10.0))
    assert pairs == 10 and p == pytest.approx(2 / 2**10)
    # pairs with a missing side are dropped
    assert metrics.wilcoxon_paired(np.array([1.0, np.nan, 3.0]), np.array([0.0, 1.0, np.nan]))[2] == 1


def test_colour_comparisons_respect_the_pairing():
    t = np.arange(30.0) * 10
    white = {"consensus_time": t + 1, "exit": np.r_[np.ones(12), np.zeros(18)].astype(bool)}
    black = {"consensus_time": t, "exit": np.zeros(30, bool)}
    cells = {("hc1", "White", 0.5): white, ("hc1", "Black", 0.5): black,
             ("vm", "White", 0.5): black, ("vm", "Black", 0.5): dict(black)}
    rows = {(r["a"], r["metric"]): r for r in metrics.pairwise_tests(cells) if r["comparison"] == "dominant"}
    # a 1 s shift on every pair: invisible to Mann-Whitney (p ~ 1), clear to the paired test
    assert rows["hc1", "consensus_time"]["test"] == "wilcoxon" and rows["hc1", "consensus_time"]["p"] < 1e-5
    assert metrics.mann_whitney(white["consensus_time"], black["consensus_time"])[1] > 0.5
    assert rows["hc1", "exit"]["test"] == "mcnemar" and rows["hc1", "exit"]["p"] == pytest.approx(2 / 2**12)
    assert rows["vm", "exit"]["test"] == "identical" and np.isnan(rows["vm", "exit"]["p"])
    assert not rows["vm", "exit"]["significant"]
    unpaired = {(r["a"], r["metric"]): r for r in metrics.pairwise_tests(cells, paired_colours=False)
                if r["comparison"] == "dominant"}
    assert unpaired["hc1", "consensus_time"]["test"] == "mann-whitney"
    assert unpaired["hc1", "exit"]["test"] == "fisher" and unpaired["vm", "exit"]["p"] == 1.0
    between = [r for r in metrics.pairwise_tests(cells) if r["comparison"] == "mechanism"]
    assert {r["test"] for r in between} == {"mann-whitney", "fisher"}


def test_cell_cache_knows_the_genome(tmp_path):
    from cdmjax.evolution.individuals import save_individuals
    rng = np.random.default_rng(0)
    a, b = rng.uniform(-2, 2, (2, 19)), rng.uniform(-2, 2, (2, 19))
    save_individuals(tmp_path / "a.json", [dict(run=0, fitness=1.0, genome=a[0]), dict(run=1, fitness=1.0, genome=a[1])])
    save_individuals(tmp_path / "b.json", [dict(run=0, fitness=1.0, genome=b[0]), dict(run=1, fitness=1.0, genome=a[1])])
    args = ["--mechanisms", "hc2", "--difficulties", "0.52", "--settings", "5", "--duration", "60",
            "--dominants", "White", "--out", str(tmp_path / "o")]
    assert benchmark.main(args + ["--evolved", str(tmp_path / "a.json")]) == 0
    first = {r["mechanism"]: r for r in read(tmp_path / "o" / "summary.csv")}
    assert benchmark.main(args + ["--evolved", str(tmp_path / "b.json")]) == 0
    second = {r["mechanism"]: r for r in read(tmp_path / "o" / "summary.csv")}
    assert len(list((tmp_path / "o" / "raw").glob("evo0-*"))) == 2  # a new cell for the new evo0
    assert len(list((tmp_path / "o" / "raw").glob("evo1-*"))) == 1  # evo1 is the same genome: reused
    fresh = tmp_path / "fresh"
    assert benchmark.main(args[:-1] + [str(fresh), "--evolved", str(tmp_path / "b.json")]) == 0
    assert read(fresh / "summary.csv") == read(tmp_path / "o" / "summary.csv")
    assert second["evo1"] == first["evo1"] and second["hc2"] == first["hc2"]


def test_independent_colours_draw_other_black_runs(tmp_path):
    args = ["--mechanisms", "hc2", "--difficulties", "0.25", "--settings", "8", "--duration", "120"]
    assert benchmark.main(args + ["--out", str(tmp_path / "p")]) == 0
    assert benchmark.main(args + ["--independent-colours", "--out", str(tmp_path / "i")]) == 0
    paired = {(r["dominant"]): r for r in read(tmp_path / "p" / "summary.csv")}
    indep = {(r["dominant"]): r for r in read(tmp_path / "i" / "summary.csv")}
    assert paired["White"]["mean_consensus_time"] == paired["Black"]["mean_consensus_time"]
    assert indep["White"] == {**paired["White"]}  # White cells are the same draw
    assert indep["Black"]["mean_consensus_time"] != paired["Black"]["mean_consensus_time"]
    tests = {(r["comparison"], r["metric"]): r["test"] for r in read(tmp_path / "i" / "mannwhitney.csv")}
    assert tests["dominant", "consensus_time"] == "mann-whitney" and tests["dominant", "exit"] == "fisher"
    tests = {(r["comparison"], r["metric"]): r["test"] for r in read(tmp_path / "p" / "mannwhitney.csv")}
    assert tests["dominant", "exit"] == "identical"
    # the two protocols never share a folder
    assert benchmark.main(args + ["--independent-colours", "--out", str(tmp_path / "p")]) == 2


def test_broken_cache_and_file_as_out_are_clear_errors(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["--mechanisms", "hc2", "--difficulties", "0.25", "--settings", "3", "--duration", "30",
            "--dominants", "White", "--out", str(out)]
    assert benchmark.main(args) == 0
    cell = out / "raw" / "hc2_rho0.25_White.npz"
    cell.write_bytes(cell.read_bytes()[:40])  # truncated
    assert benchmark.main(args) == 2
    assert "hc2_rho0.25_White.npz is not a readable cell" in capsys.readouterr().err
    np.savez(cell, something=np.zeros(3))  # foreign
    assert benchmark.main(args) == 2
    assert "is not a benchmark cell" in capsys.readouterr().err
    (tmp_path / "f").write_text("x")
    assert benchmark.main(args[:-1] + [str(tmp_path / "f")]) == 2
    assert "is a file" in capsys.readouterr().err


def test_chosen_networks_and_the_target_table(tmp_path, capsys):
    from cdmjax.evolution.individuals import save_individuals
    rng = np.random.default_rng(1)
    save_individuals(tmp_path / "n.json", [dict(run=r, fitness=1.0, genome=rng.uniform(-2, 2, 19)) for r in range(3)])
    args = ["--mechanisms", "hc2", "--difficulties", "0.52", "--settings", "4", "--duration", "40",
            "--evolved", str(tmp_path / "n.json"), "--out", str(tmp_path / "o")]
    assert benchmark.main(args + ["--evolved-runs", "2"]) == 0
    nets = {r["mechanism"] for r in read(tmp_path / "o" / "summary.csv")} - {"hc2", "EVO"}
    assert nets == {"evo2"}
    rows = read(tmp_path / "o" / "target.csv")
    assert [(r["network"], r["dominant"]) for r in rows] == [("evo2", "White"), ("evo2", "Black")]
    assert "| evo2 |" in (tmp_path / "o" / "target.md").read_text()
    for bad in (["--evolved-runs", "5"], ["--evolved-runs", "x"]):
        assert benchmark.main(args[:-1] + [str(tmp_path / "bad")] + bad) == 2
        assert not (tmp_path / "bad").exists()
    assert "holds no run [5]" in capsys.readouterr().err


def test_the_preset_flag_reaches_the_kernel(tmp_path):
    """`--preset argos` runs the argos model: the command's cell equals run_cell under that
    preset run for run, and differs from the paper preset's on the same seed."""
    from cdmjax import benchmark as bench
    from cdmjax import mechanisms

    out = tmp_path / "argos"
    args = ["--mechanisms", "hc2", "--difficulties", "0.52", "--settings", "4", "--duration", "80",
            "--dominants", "White", "--preset", "argos", "--out", str(out)]
    assert benchmark.main(args) == 0
    (row,) = read(out / "summary.csv")
    protocol = bench.Protocol(settings=4, duration=80.0, preset="argos")
    cell = bench.run_cell(mechanisms.get("hc2"), 0.52, "White", protocol)
    s = metrics.summarize(cell["consensus_time"], cell["exit"])
    assert float(row["exit_probability"]) == pytest.approx(s["exit_probability"])
    assert (np.isnan(s["mean_consensus_time"]) and row["mean_consensus_time"] in ("", "nan")) or \
        float(row["mean_consensus_time"]) == pytest.approx(s["mean_consensus_time"], rel=1e-6)
    runs = [r for r in io.read_csv(out / "runs.csv.gz") if r["mechanism"] == "hc2"]
    times = np.array([float(r["consensus_time"]) if r["consensus_time"] not in ("", "nan") else np.nan for r in runs])
    paper = bench.run_cell(mechanisms.get("hc2"), 0.52, "White", bench.Protocol(settings=4, duration=80.0))
    np.testing.assert_allclose(times, cell["consensus_time"], rtol=1e-6)
    assert not np.allclose(np.nan_to_num(times, nan=-1), np.nan_to_num(paper["consensus_time"], nan=-1))


def test_several_evolutions_are_benchmarked_together_with_rows_named_by_replicate(tmp_path):
    from cdmjax.evolution.individuals import is_network, network_key, network_label, replicate_tags, save_individuals

    rng = np.random.default_rng(0)
    folders = []
    for seed in (1, 2):
        folder = tmp_path / f"evo_seed{seed}"
        save_individuals(folder / "best_individuals.json",
                         [dict(run=r, fitness=1.0, genome=rng.uniform(-3, 3, 19)) for r in (0, 1)],
                         extra={"setup": {"seed": seed, "network": "ann"}})
        folders.append(folder)
    assert replicate_tags(folders) == ["s1", "s2"] and replicate_tags(folders[:1]) == [""]
    assert replicate_tags([folders[0], folders[0]]) == ["e0", "e1"]  # the same seed twice
    assert is_network("s1-evo3") and network_key("s1-evo3") == ("s1", 3) and network_label("s1-evo3") == "s1 run 3"
    assert not is_network("EVO") and not is_network("s1evo3") and network_key("evo7") == ("", 7)
    out = tmp_path / "b"
    args = ["--mechanisms", "vm,mr", "--difficulties", "0.52", "--settings", "4", "--duration", "40",
            "--out", str(out), "--evolved", str(folders[0]), "--evolved", str(folders[1])]
    assert benchmark.main(args) == 0
    rows = {r["mechanism"] for r in read(out / "summary.csv")}
    assert rows == {"vm", "mr", "s1-evo0", "s1-evo1", "s2-evo0", "s2-evo1", "EVO"}
    assert "s2-evo1" in (out / "evolved_networks.csv").read_text()
    reps = read(out / "evolved_replicates.csv")
    assert {r["claim"] for r in reps} == {"more_accurate", "at_100", "faster_than_mr", "faster_than_vm"}
    acc = [r for r in reps if r["claim"] == "more_accurate"]
    assert [(r["replicate"], r["networks"]) for r in acc] == [("s1", "2"), ("s2", "2"), ("pooled", "4")]
    nets = read(out / "evolved_networks.csv")
    for r in reps:  # each replicate's count is the networks' own rows: both colours meet the claim
        if r["claim"].startswith("faster"):
            members = {n["network"] for n in nets if r["replicate"] == "pooled" or n["network"].startswith(r["replicate"])}
            hit = {m for m in members if all(n[r["claim"]] == "True" for n in nets if n["network"] == m)}
            assert int(r["count"]) == len(hit), r
    pooled = acc[2]
    assert float(pooled["rate"]) == pytest.approx((int(acc[0]["count"]) + int(acc[1]["count"])) / 4)
    assert float(pooled["rate_lo"]) <= float(pooled["rate"]) <= float(pooled["rate_hi"])
    from scipy import stats
    assert float(pooled["p_paper_count"]) == pytest.approx(stats.binom.pmf(7, 10, float(pooled["rate"])))
    md = (out / "evolved_vs_rules.md").read_text()
    assert "| EVO s1 |" in md and "| EVO s2 |" in md
    # EVO s1 is the median of s1's two networks
    summary = {(r["mechanism"], r["dominant"]): r for r in read(out / "summary.csv")}
    e = [float(summary[f"s1-evo{k}", "White"]["exit_probability"]) for k in (0, 1)]
    line = next(x for x in md.splitlines() if x.startswith("| White | EVO s1 |"))
    assert f"{100 * np.median(e):.1f} %" in line
    assert "Per replicate and pooled" in (out / "evolved_vs_rules.md").read_text()
