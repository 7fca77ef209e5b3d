"""Every bad input is a one-line error (exit 2, no traceback) before any compute, and
nothing is left half-written."""

import json

import numpy as np
import pytest

from cdmjax import io
from cdmjax.evolution.individuals import save_individuals
from cdmjax.commands import analyze, benchmark, evolve, fidelity, report, snapshots

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

TINY_EVOLVE = ["--runs", "2", "--population", "6", "--patterns", "1", "--duration", "8", "--generations", "2"]


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert err and err[-1].startswith("error: ") and "Traceback" not in "\n".join(err)
    return err[-1]


def _individuals(path, genome):
    doc = {"format": "cdmjax.best_individuals/1", "n_genes": 19,
           "individuals": [{"run": 0, "fitness": 1.0, "generation": 1, "genome": genome}]}
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize("genome,message", [
    ([0.1] * 18, "shape (18,)"), ([[0.1] * 19], "shape (1, 19)"), ([0.1] * 18 + [float("nan")], "non-finite"),
    (["a"] * 19, "not a list of numbers")])
def test_bad_genomes_are_refused_by_every_command(tmp_path, capsys, genome, message):
    path = _individuals(tmp_path / "best.json", genome)
    assert benchmark.main(["--evolved", str(path), "--settings", "2", "--out", str(tmp_path / "b")]) == 2
    assert message in _one_line_error(capsys)
    assert analyze.main(["--evolved", str(path), "--out", str(tmp_path / "a")]) == 2
    assert message in _one_line_error(capsys)
    assert not (tmp_path / "b").exists() and not (tmp_path / "a").exists()


def test_not_json_and_foreign_json_are_refused(tmp_path, capsys):
    (tmp_path / "x.json").write_text("{not json")
    assert benchmark.main(["--evolved", str(tmp_path / "x.json"), "--out", str(tmp_path / "b")]) == 2
    assert "is not JSON" in _one_line_error(capsys)
    (tmp_path / "y.json").write_text("[1, 2]")
    assert benchmark.main(["--evolved", str(tmp_path / "y.json"), "--out", str(tmp_path / "b")]) == 2
    assert "is not a cdmjax.best_individuals/1 file" in _one_line_error(capsys)


def test_corrupt_or_foreign_checkpoints_are_refused(tmp_path, capsys):
    out = tmp_path / "e"
    assert evolve.main(TINY_EVOLVE + ["--out", str(out)]) == 0
    ckpt = out / "checkpoint.npz"
    good = ckpt.read_bytes()
    ckpt.write_bytes(good[: len(good) // 2])  # truncated
    assert evolve.main(TINY_EVOLVE[:-1] + ["4", "--out", str(out), "--resume"]) == 2
    assert "is not a readable checkpoint" in _one_line_error(capsys)
    np.savez(ckpt, weights=np.zeros(3))  # foreign
    assert evolve.main(TINY_EVOLVE[:-1] + ["4", "--out", str(out), "--resume"]) == 2
    assert "is not an evolution checkpoint" in _one_line_error(capsys)
    ckpt.write_bytes(good)  # another setup's state (population 6 vs 8)
    assert evolve.main(TINY_EVOLVE[:-1] + ["4", "--out", str(out), "--resume", "--population", "8"]) == 2
    assert "another setup" in _one_line_error(capsys)
    log = (out / "log.csv").read_text()
    assert evolve.main(TINY_EVOLVE[:-1] + ["4", "--out", str(out), "--resume"]) == 0  # the good one resumes
    assert (out / "log.csv").read_text().startswith(log)


def test_results_of_another_model_are_refused(tmp_path, capsys):
    """A changed default (here refresh_known_sender) is caught on reuse."""
    out = tmp_path / "e"
    assert evolve.main(TINY_EVOLVE + ["--out", str(out)]) == 0
    ckpt = out / "checkpoint.npz"
    with np.load(ckpt) as z:
        arrays = {k: z[k] for k in z.files}
    model = json.loads(str(arrays.pop("model")))
    io.atomic_write_npz(ckpt, **arrays)  # no record: written before records, under the legacy model
    assert evolve.main(TINY_EVOLVE[:-1] + ["3", "--out", str(out), "--resume"]) == 2
    assert "another model" in _one_line_error(capsys)
    io.atomic_write_npz(ckpt, model=np.array(json.dumps({**model, "comm_range": 0.5})), **arrays)
    assert evolve.main(TINY_EVOLVE[:-1] + ["3", "--out", str(out), "--resume"]) == 2
    assert "another model" in _one_line_error(capsys)
    del model["refresh_known_sender"]  # a record older than a field: that field's value now
    io.atomic_write_npz(ckpt, model=np.array(json.dumps(model)), **arrays)
    assert evolve.main(TINY_EVOLVE[:-1] + ["3", "--out", str(out), "--resume"]) == 0

    b = tmp_path / "b"
    args = ["--settings", "2", "--duration", "5", "--difficulties", "0.25", "--mechanisms", "mr", "--out", str(b)]
    assert benchmark.main(args) == 0
    meta = json.loads((b / "protocol.json").read_text())
    del meta["model"]  # a folder written before model records
    (b / "protocol.json").write_text(json.dumps(meta))
    assert benchmark.main(args) == 2
    assert "another protocol, model" in _one_line_error(capsys)


@pytest.mark.parametrize("command,args", [
    (benchmark.main, ["--settings", "2", "--duration", "inf"]),
    (evolve.main, TINY_EVOLVE[:-4] + ["--duration", "inf"]),
    (fidelity.main, ["--settings", "2", "--duration", "inf"])])
def test_infinite_duration_is_refused(tmp_path, capsys, command, args):
    assert command(args + ["--out", str(tmp_path / "o")]) == 2
    assert "positive and finite" in _one_line_error(capsys)
    assert not (tmp_path / "o").exists()


def test_an_output_folder_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    best = tmp_path / "best.json"
    save_individuals(best, [dict(run=0, fitness=1.0, genome=np.zeros(19))])
    (tmp_path / "res").mkdir()
    io.atomic_write_csv(tmp_path / "res" / "summary.csv", [dict(mechanism="vm", dominant="White", rho=0.25)])
    for command, args in ((benchmark.main, ["--settings", "2"]), (evolve.main, TINY_EVOLVE),
                          (fidelity.main, ["--settings", "2"]), (analyze.main, ["--evolved", str(best)]),
                          (report.main, ["--results", str(tmp_path / "res")])):
        assert command(args + ["--out", str(f)]) == 2, command
        assert "is a file" in _one_line_error(capsys)
    assert f.read_text() == "x"
    evo = tmp_path / "evo"  # an evolution folder with a snapshot: only --out is wrong
    save_individuals(evo / "snapshots" / "best_gen0050.json", [dict(run=0, fitness=1.0, genome=np.zeros(19))])
    assert snapshots.main(["--evolved", str(evo), "--out", str(f)]) == 2
    assert "is a file" in _one_line_error(capsys)
    assert snapshots.main(["--evolved", str(tmp_path), "--out", str(tmp_path / "s")]) == 2
    assert "no snapshots" in _one_line_error(capsys)
    assert f.read_text() == "x" and not (tmp_path / "s").exists()


def test_evolution_difficulty_outside_the_unit_interval_is_refused(tmp_path, capsys):
    assert evolve.main(TINY_EVOLVE + ["--difficulty", "1.5", "--out", str(tmp_path / "o")]) == 2
    assert "difficulty" in _one_line_error(capsys) and not (tmp_path / "o").exists()


@pytest.mark.parametrize("preset,message", [
    ("nope", "unknown preset 'nope'"), ("paper:nope=1", "unknown field 'nope'"),
    ("paper:listen_during_exploration=maybe", "takes true or false"), ("paper:queue_size=2.5", "takes int"),
    ("paper:queue_size", "FIELD=VALUE"), ("paper:n_robots=21", "even")])
def test_a_bad_preset_is_refused_before_any_compute(tmp_path, capsys, preset, message):
    with pytest.raises(SystemExit) as e:
        evolve.main(TINY_EVOLVE + ["--preset", preset, "--out", str(tmp_path / "o")])
    assert e.value.code == 2 and message in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_ga_ranges_must_be_positive_and_the_mutation_range_is_the_paper_ga_s(tmp_path, capsys):
    assert evolve.main(TINY_EVOLVE + ["--init-range", "0", "--out", str(tmp_path / "o")]) == 2
    assert "init_range must be positive" in _one_line_error(capsys)
    assert evolve.main(TINY_EVOLVE + ["--strategy", "CMA_ES", "--mutation-range", "0.1",
                                      "--out", str(tmp_path / "o")]) == 2
    assert "the paper GA's" in _one_line_error(capsys) and not (tmp_path / "o").exists()
