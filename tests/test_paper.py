"""The paper's Table 1 in the default suite: every rule at rho* = 0.25, the column this
project reproduces, sized to catch a model 7 % off; all 32 cells with -m slow.

The paper's values come from this folder's own copy of Table 1 (`data/paper_table1.csv`,
typed from the paper), not from the code under test. A cell must lie within Z standard
errors of the paper's T_N and E_N; the standard error counts both samples: this run's
(its runs' spread, and the binomial one of its E_N) and the paper's 1000 settings, whose
spread the paper does not give (estimated by ours). The default run tests VM, MR and
HC2 White-dominant (their Black cells mirror these run for run) and HC1 in both colours,
on SETTINGS settings each (VM, the widest spread, on VM_SETTINGS), at Z = 4: a correct
model fails one of the ten comparisons (T_N and E_N of five cells) at one seed with
probability about 6e-4 (HC1 Black, 4 % faster than the paper's, lies 3.6 standard errors off,
a difference docs/fidelity.md states; a smaller Z would fail it). Its power against a
model whose T_N is 7 % off the paper's is printed by `pytest -s` and stated in
docs/testing.md; the paper's own sampling error (1.3 % of VM's T_N) bounds it.
"""

import csv
import math

import numpy as np
import pytest

from pathlib import Path
from scipy import stats

from cdmjax import benchmark, io, mechanisms, metrics
from cdmjax.swarm.arena import BLACK, WHITE

SETTINGS, VM_SETTINGS, PAPER_SETTINGS, Z = 2000, 4000, 1000, 4.0
SHIFT = 0.07  # the relative T_N error the default run is sized to catch


def paper_table() -> dict:
    """{(mechanism, dominant, rho*): (T_N s, E_N fraction)} from the tests' own copy of Table 1."""
    text = (Path(__file__).parent / "data" / "paper_table1.csv").read_text().splitlines()
    rows = csv.DictReader(line for line in text if not line.startswith("#"))
    return {(r["mechanism"], r["dominant"], float(r["rho"])):
            (float(r["mean_consensus_time_s"]), float(r["exit_probability_percent"]) / 100) for r in rows}


PAPER = paper_table()


def _cell(name, preset="paper", seed=0, settings=SETTINGS, rho=0.25, dominant=WHITE):
    protocol = benchmark.Protocol(settings=settings, seed=seed, preset=preset)
    cell = benchmark.run_cell(mechanisms.get(name), rho, dominant, protocol)
    return metrics.summarize(cell["consensus_time"], cell["exit"])


def _se_t(ours: dict, n_other: int) -> float:
    """The standard error of our mean T_N minus the other's: our runs' spread, over our
    consensus count and over the other sample's (its settings at our consensus fraction)."""
    reached = ours["consensus_fraction"] * ours["settings"]
    return ours["std_consensus_time"] * math.sqrt(1 / reached + 1 / (n_other * ours["consensus_fraction"]))


def _se_e(ours: dict, n_other: int, e_other: float) -> float:
    """The standard error of our E_N minus the other's: binomial, at the two samples' pooled
    E_N (the paper's 100 % is itself a sample of 1000 settings, not a certainty)."""
    n, q = ours["settings"], ours["exit_probability"]
    pooled = (n * q + n_other * e_other) / (n + n_other)
    return math.sqrt(pooled * (1 - pooled) * (1 / n + 1 / n_other))


def power_against_shift(ours: dict, t_paper: float, shift: float = SHIFT, z: float = Z) -> float:
    """P(the cell fails | the model's true T_N is `shift` (relative) off the paper's): the
    normal approximation with the cell's standard error of both samples."""
    d = shift * t_paper / _se_t(ours, PAPER_SETTINGS)
    return float(stats.norm.cdf(d - z) + stats.norm.cdf(-d - z))


def _within(ours: dict, n_other: int, t_other: float, e_other: float, what: str, z: float = Z) -> None:
    se_t, se_e = _se_t(ours, n_other), _se_e(ours, n_other, e_other)
    q, p = ours["exit_probability"], e_other
    z_e = (q - p) / se_e if se_e > 0 else 0.0
    print(f"{what}: T {ours['mean_consensus_time']:.2f} vs {t_other:.2f} ({(ours['mean_consensus_time'] - t_other) / se_t:+.2f} SE, "
          f"SE {se_t:.2f}); E {q:.4f} vs {p:.4f} ({z_e:+.2f} SE)")
    assert abs(ours["mean_consensus_time"] - t_other) <= z * se_t, \
        f"{what}: T_N {ours['mean_consensus_time']:.1f} s against {t_other:.1f} s (SE {se_t:.2f} s)"
    assert abs(q - p) <= z * se_e or q == p, f"{what}: E_N {100 * q:.1f} % against {100 * p:.1f} % (SE {100 * se_e:.2f} pt)"


@pytest.mark.heavy
@pytest.mark.parametrize("name,dominant", [("hc2", WHITE), ("mr", WHITE), ("vm", WHITE), ("hc1", WHITE),
                                           ("hc1", BLACK)])
def test_the_paper_presets_cells_at_rho_025_match_table_1(name, dominant):
    paper_t, paper_e = PAPER[name, dominant, 0.25]
    settings = VM_SETTINGS if name == "vm" else SETTINGS
    ours = _cell(name, dominant=dominant, settings=settings)
    assert ours["settings"] == settings and ours["consensus_fraction"] > 0.99
    print(f"{name} {dominant}: power against a {100 * SHIFT:.0f} % shift {power_against_shift(ours, paper_t):.2f}")
    _within(ours, PAPER_SETTINGS, paper_t, paper_e, f"{name} {dominant} against the paper's Table 1")


def test_the_power_against_a_shift_on_a_hand_worked_cell():
    # SD 10 s over 1000 runs, all reaching a consensus (SE sqrt(0.1 + 0.1) = 0.447 s), T 100 s: a 2 s shift is
    # 4.47 SE, so at Z = 4 the cell fails with probability Phi(0.47) (+ a negligible lower tail)
    ours = dict(consensus_fraction=1.0, settings=1000, std_consensus_time=10.0, mean_consensus_time=100.0)
    se = 10 * math.sqrt(0.002)
    assert power_against_shift(ours, 100.0, shift=0.02) == pytest.approx(
        stats.norm.cdf(2 / se - 4) + stats.norm.cdf(-4 - 2 / se))
    assert power_against_shift(ours, 100.0, shift=0.02) == pytest.approx(0.681, abs=1e-3)
    # a larger spread, less power: SD 20 s, a 2 s shift is 2.24 SE
    ours["std_consensus_time"] = 20.0
    assert power_against_shift(ours, 100.0, shift=0.02) == pytest.approx(stats.norm.cdf(2 / (2 * se) - 4), abs=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("rho", [0.25, 0.52, 0.67, 0.82])
def test_every_cell_of_table_1_at_1000_settings(rho):
    """All 32 cells (four rules, both colours) at the paper's 1000 settings, within Z = 4
    standard errors of both samples (the default model's largest is 3.8: VM at 0.67)."""
    for name in ("vm", "mr", "hc1", "hc2"):
        for dominant in (WHITE, BLACK):
            paper_t, paper_e = PAPER[name, dominant, rho]
            ours = _cell(name, settings=1000, rho=rho, dominant=dominant)
            _within(ours, PAPER_SETTINGS, paper_t, paper_e, f"{name} {dominant} at {rho:g}", z=4.0)


def test_an_argos_preset_cell_matches_the_stored_fidelity_study():
    """HC2 under the argos preset, on settings of another seed than the stored study's
    (seed 0, 300 settings), against that study's stored cell."""
    stored = next(r for r in io.read_csv(Path(__file__).parent.parent / "docs" / "results" / "fidelity"
                                         / "argos_300settings.csv")
                  if (r["variant"], r["mechanism"], r["dominant"], r["rho"]) == ("base", "hc2", WHITE, "0.25"))
    ours = _cell("hc2", preset="argos", seed=1, settings=200)
    _within(ours, int(stored["settings"]), float(stored["mean_consensus_time"]), float(stored["exit_probability"]),
            "hc2 (argos) against docs/results/fidelity/argos_300settings.csv")
    assert np.isfinite(ours["mean_consensus_time"])
