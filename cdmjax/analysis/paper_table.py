"""The paper's Table 1 (Kaiser 2024) and how far a benchmark's cells lie from it.

The table ships with the package (`cdmjax/data/paper_table1.csv`). A cell is compared in
standard errors that count both samples: ours and the paper's 1000 settings, whose
spread the paper does not give (its standard error is estimated with ours).
"""

from __future__ import annotations

import csv
import math
from importlib import resources

import numpy as np

PAPER_SETTINGS = 1000  # settings per cell of the paper's Table 1


def paper_table() -> dict[tuple[str, str, float], tuple[float, float]]:
    """{(mechanism, dominant, rho*): (mean T_N in s, E_N as a fraction)} of Table 1, for
    vm, mr, hc1, hc2 and evo (the median of the paper's ten networks) at rho* 0.25, 0.52,
    0.67, 0.82, dominant "Black" and "White"."""
    text = (resources.files("cdmjax") / "data" / "paper_table1.csv").read_text()
    rows = csv.DictReader(line for line in text.splitlines() if not line.startswith("#"))
    return {(r["mechanism"], r["dominant"], float(r["rho"])):
            (float(r["mean_consensus_time_s"]), float(r["exit_probability_percent"]) / 100) for r in rows}


def cell_deviation(consensus_time, exits, paper_t: float, paper_e: float,
                   paper_settings: int = PAPER_SETTINGS) -> dict:
    """How far one of our cells lies from the paper's, in standard errors.

    consensus_time: (n,) seconds, NaN where a run reached no consensus; exits: (n,) 0/1.
    z_T = (mean T - paper_t) / sqrt(s^2 / n_c + s^2 / (paper_settings * f)), with s the
    SD of our consensus times, n_c their count and f our consensus fraction (the paper's
    spread and consensus count estimated by ours); z_E = (E - paper_e) / sqrt(p (1 - p)
    (1 / n + 1 / paper_settings)), p the two samples' pooled E (0 where both are 0 or 1).
    """
    t = np.asarray(consensus_time, float)
    e = np.asarray(exits, float)
    n = e.size
    done = t[np.isfinite(t)]
    mean_t = float(done.mean()) if done.size else math.nan
    sd = float(done.std(ddof=1)) if done.size > 1 else math.nan
    frac = done.size / n
    se_t = sd * math.sqrt(1 / done.size + 1 / (paper_settings * frac)) if done.size > 1 else math.nan
    p_ours = float(e.mean())
    pooled = (n * p_ours + paper_settings * paper_e) / (n + paper_settings)
    se_e = math.sqrt(pooled * (1 - pooled) * (1 / n + 1 / paper_settings))
    z_e = (p_ours - paper_e) / se_e if se_e > 0 else 0.0
    diff = mean_t - paper_t
    z_t = diff / se_t if se_t > 0 else (0.0 if diff == 0 else math.copysign(math.inf, diff))
    return dict(mean_consensus_time=mean_t, sd_consensus_time=sd, se_T=se_t, z_T=z_t,
                exit_probability=p_ours, se_E=se_e, z_E=z_e, rel_T=mean_t / paper_t - 1,
                dE_points=100 * (p_ours - paper_e))


def distance(deviations) -> float:
    """The sum of z_T^2 + z_E^2 over cells (`cell_deviation`s): how far a model's table
    lies from the paper's, the criterion the default model is chosen by (smallest wins)."""
    return float(sum(d["z_T"] ** 2 + d["z_E"] ** 2 for d in deviations))
