"""The paper's Table 1 at rho* = 0.25 (the column this project reproduces) in the default suite.

A change of the model that moves one of these cells fails here, not only in a benchmark
read later. Each cell runs on 300 settings of the paper preset (White dominant: the
rules are colour-symmetric, so the Black cells mirror these run for run) and must lie
within Z standard errors of the paper's T_N and E_N. The standard error combines this
run's (the sample's std over its runs, and the binomial one of its E_N) with the paper's
1000 runs of the same spread. At Z = 4 a correct model fails a cell about once in 16 000
draws. The cells lie within 1.4 standard errors of the paper's (`pytest -s` prints them);
their T_N standard errors are 1.1 s (HC2), 1.4 s (MR) and 2.6 s (VM), so a change that
moves a cell's T_N by 3-14 s (4 standard errors less the cell's present offset, by cell
and direction), or its E_N by a few points, fails.
"""

import math

import numpy as np
import pytest

from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.commands.fidelity import PAPER_025
from cdmjax.swarm.arena import WHITE

SETTINGS, PAPER_SETTINGS, Z = 300, 1000, 4.0


def _cell(name, preset="paper", seed=0, settings=SETTINGS):
    protocol = benchmark.Protocol(settings=settings, seed=seed, preset=preset)
    cell = benchmark.run_cell(mechanisms.get(name), 0.25, WHITE, protocol)
    return metrics.summarize(cell["consensus_time"], cell["exit"])


def _within(ours: dict, n_other: int, t_other: float, e_other: float, what: str) -> None:
    reached = ours["consensus_fraction"] * ours["settings"]
    se_t = ours["std_consensus_time"] * math.sqrt(1 / reached + 1 / n_other)
    q, p = ours["exit_probability"], e_other
    floor = 1.0 / ours["settings"]  # a cell at 100 % still has a resolution of one run
    se_e = math.sqrt(max(q * (1 - q), floor) / ours["settings"] + p * (1 - p) / n_other)
    print(f"{what}: T {ours['mean_consensus_time']:.2f} vs {t_other:.2f} ({(ours['mean_consensus_time'] - t_other) / se_t:+.2f} SE, "
          f"SE {se_t:.2f}); E {q:.4f} vs {p:.4f} ({(q - p) / se_e:+.2f} SE)")
    assert abs(ours["mean_consensus_time"] - t_other) <= Z * se_t, \
        f"{what}: T_N {ours['mean_consensus_time']:.1f} s against {t_other:.1f} s (SE {se_t:.2f} s)"
    assert abs(q - p) <= Z * se_e, f"{what}: E_N {100 * q:.1f} % against {100 * p:.1f} % (SE {100 * se_e:.2f} pt)"


@pytest.mark.parametrize("name", ["hc2", "mr", "vm"])
def test_the_paper_presets_cells_at_rho_025_match_table_1(name):
    paper_t, paper_e = PAPER_025[name, WHITE]
    ours = _cell(name)
    assert ours["settings"] == SETTINGS and ours["consensus_fraction"] > 0.99
    _within(ours, PAPER_SETTINGS, paper_t, paper_e / 100, f"{name} against the paper's Table 1")


def test_an_argos_preset_cell_matches_the_stored_fidelity_study():
    """HC2 under the argos preset, on settings of another seed than the stored study's
    (seed 0, 300 settings), against that study's stored cell."""
    from pathlib import Path

    stored = next(r for r in io.read_csv(Path(__file__).parent.parent / "docs" / "results" / "fidelity"
                                         / "argos_300settings.csv")
                  if (r["variant"], r["mechanism"], r["dominant"], r["rho"]) == ("base", "hc2", WHITE, "0.25"))
    ours = _cell("hc2", preset="argos", seed=1, settings=200)
    _within(ours, int(stored["settings"]), float(stored["mean_consensus_time"]), float(stored["exit_probability"]),
            "hc2 (argos) against docs/results/fidelity/argos_300settings.csv")
    assert np.isfinite(ours["mean_consensus_time"])
