"""Every notebook runs top to bottom (with small settings), computes what it should, and is stored without outputs."""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parent.parent / "notebooks").glob("*.ipynb"))


def test_there_are_notebooks():
    assert len(NOTEBOOKS) >= 4


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.name)
def test_notebook_is_stored_without_outputs(path):
    nb = nbformat.read(path, as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code":
            assert cell.outputs == [] and cell.execution_count is None, path.name


# A cell appended to each notebook before it runs: asserts on values the notebook computed.
CHECKS = {
    "01_quickstart.ipynb": """
assert len(trace.opinion) == int(round(duration / config.dt)) and set(np.unique(trace.opinion)) <= {0, 1}
assert np.all(np.asarray(trace.position) >= 0) and np.all(np.asarray(trace.position) <= params.arena_size)
assert bool(result.exit) == (not np.isnan(float(result.correct_time)))
""",
    "02_new_rule.ipynb": """
by = {(n, r): (t, e) for n, r, t, e in rows}
assert set(n for n, _ in by) == {"vm", "mr", "hc1", "hc2", "unanimous"}
assert by["hc2", 0.25][1] >= 0.75 and by["unanimous", 0.25][1] >= 0.5  # rho* = 0.25 is easy
assert all(0 <= e <= 1 for _, e in by.values())
""",
    "03_evolve.ipynb": """
assert best.shape == (setup.generations, setup.runs) and int(state.generation) == setup.generations
assert np.allclose(best * 20, np.round(best * 20)) and np.allclose(mean * 20 * setup.population, np.round(mean * 20 * setup.population))  # F: a min of fractions of 20 robots
from cdmjax.evolution.fitness import swarm_fitness
inds = evo.best_individuals(state)
runs = evo.evaluation_runs(np.stack([i["genome"] for i in inds]), int(state.generation))  # simulate(), not the batched fitness
assert np.allclose(np.asarray(swarm_fitness(runs.late_correct_fraction, "min")), best[-1]), (runs.late_correct_fraction, best[-1])
assert wide.setup.genome_size == (4 * 4 + 4) + (4 * 4 + 4) + (4 + 1) and wide_state.population.shape[-1] == 45
assert int(wide_state.generation) == wide.setup.generations
""",
    "04_shap.ipynb": """
assert np.abs(values.sum(1) + res["base_value"] - model(data)).max() < 1e-9
assert set(imp) == {"w+l", "g", "o"} and max(imp.values()) > 0
""",
}


def test_every_notebook_has_a_check():
    assert {p.name for p in NOTEBOOKS} == set(CHECKS)


# The quick start runs by default; the others compile kernels no other test needs: -m slow.
# `.ci/run`'s documentation build executes every notebook at its full settings as well.
SLOW_NOTEBOOKS = {"02_new_rule.ipynb", "03_evolve.ipynb", "04_shap.ipynb"}


@pytest.mark.parametrize("path", [pytest.param(p, marks=pytest.mark.slow) if p.name in SLOW_NOTEBOOKS else p
                                  for p in NOTEBOOKS], ids=lambda p: p.name)
@pytest.mark.heavy
def test_notebook_runs(path, monkeypatch):
    monkeypatch.setenv("CDMJAX_NOTEBOOK_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    root = str(Path(__file__).parent.parent)
    monkeypatch.setenv("PYTHONPATH", root + os.pathsep + os.environ.get("PYTHONPATH", ""))
    nb = nbformat.read(path, as_version=4)
    nb.cells.append(nbformat.v4.new_code_cell(CHECKS[path.name]))
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
