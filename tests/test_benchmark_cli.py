import csv
import os

import numpy as np
import pytest

from cdmjax import metrics
from experiments import benchmark

SMALL = ["--mechanisms", "vm,hc1", "--difficulties", "0.25", "--settings", "6", "--duration", "60"]


def read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_benchmark_writes_every_output_and_resumes(tmp_path):
    out = tmp_path / "b"
    assert benchmark.main(SMALL + ["--out", str(out)]) == 0
    for name in ("summary.csv", "table1.md", "table1.tex", "mannwhitney.csv", "runs.csv", "fig6.png", "fig6.pdf"):
        assert (out / name).exists(), name
    rows = read(out / "summary.csv")
    assert {"mechanism", "dominant", "rho", "settings", "mean_consensus_time", "exit_probability"} <= set(rows[0])
    assert {(r["mechanism"], r["dominant"]) for r in rows} == {(m, d) for m in ("vm", "hc1") for d in ("White", "Black")}
    for r in rows:
        assert 0.0 <= float(r["exit_probability"]) <= 1.0 and int(r["settings"]) == 6
    assert len(read(out / "runs.csv")) == 4 * 6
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
                                 ["--evolved", "/nonexistent/folder"], ["--dominant", "Grey"]])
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
