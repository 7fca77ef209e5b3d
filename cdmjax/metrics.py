"""Benchmark metrics: mean consensus time T_N, exit probability E_N, Mann-Whitney U tests."""

from __future__ import annotations

import itertools

import numpy as np
from scipy import stats


def mean_consensus_time(consensus_time: np.ndarray) -> float:
    """Mean T_N over the runs that reached a consensus (NaN entries = no consensus)."""
    t = np.asarray(consensus_time, dtype=float)
    reached = ~np.isnan(t)
    return float(np.mean(t[reached])) if reached.any() else float("nan")


def exit_probability(exit_: np.ndarray) -> float:
    """E_N: fraction of runs in which all robots came to hold the dominant colour."""
    return float(np.mean(np.asarray(exit_, dtype=bool)))


def summarize(consensus_time: np.ndarray, exit_: np.ndarray) -> dict:
    """Summary statistics of one benchmark cell."""
    t = np.asarray(consensus_time, dtype=float)
    reached = ~np.isnan(t)
    return {
        "settings": int(t.size),
        "mean_consensus_time": mean_consensus_time(t),
        "exit_probability": exit_probability(exit_),
        "consensus_fraction": float(np.mean(reached)),
        "median_consensus_time": float(np.median(t[reached])) if reached.any() else float("nan"),
        "std_consensus_time": float(np.std(t[reached], ddof=1)) if reached.sum() > 1 else float("nan"),
    }


def mann_whitney(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two-sided Mann-Whitney U test; (U, p). NaN entries are dropped; p = NaN if a side is empty."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if a.size == 0 or b.size == 0:
        return float("nan"), float("nan")
    if np.all(a == a[0]) and np.all(b == b[0]) and a[0] == b[0]:
        return float(a.size * b.size / 2), 1.0  # identical constant samples
    res = stats.mannwhitneyu(a, b, alternative="two-sided")
    return float(res.statistic), float(res.pvalue)


def pairwise_tests(cells: dict, metric_names=("consensus_time", "exit")) -> list[dict]:
    """Mann-Whitney tests between mechanisms (same rho, dominant) and between dominant colours.

    Args:
        cells: {(mechanism, dominant, rho): {"consensus_time": array, "exit": array}}.
    Returns:
        rows with keys comparison, rho, dominant, a, b, metric, u, p, significant.
    """
    rows = []
    mechs = list(dict.fromkeys(k[0] for k in cells))
    rhos = sorted({k[2] for k in cells})
    for rho in rhos:
        for dom in ("White", "Black"):
            for a, b in itertools.combinations(mechs, 2):
                if (a, dom, rho) in cells and (b, dom, rho) in cells:
                    for metric in metric_names:
                        u, p = mann_whitney(np.asarray(cells[(a, dom, rho)][metric], float),
                                            np.asarray(cells[(b, dom, rho)][metric], float))
                        rows.append(dict(comparison="mechanism", rho=rho, dominant=dom, a=a, b=b,
                                         metric=metric, u=u, p=p, significant=bool(p < 0.05)))
        for m in mechs:
            if (m, "White", rho) in cells and (m, "Black", rho) in cells:
                for metric in metric_names:
                    u, p = mann_whitney(np.asarray(cells[(m, "White", rho)][metric], float),
                                        np.asarray(cells[(m, "Black", rho)][metric], float))
                    rows.append(dict(comparison="dominant", rho=rho, dominant="White-Black", a=m, b=m,
                                     metric=metric, u=u, p=p, significant=bool(p < 0.05)))
    return rows
