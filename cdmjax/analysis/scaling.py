"""How a rule's consensus time grows with the swarm size: fits over a sweep's swarm sizes.

For each rule and rho*, the mean consensus time T(N) (the two colours' means averaged)
is fitted as a power law, log T = log c + alpha log N (least squares; alpha 0: no
growth, 1: like N), and separately as T = a + b ln N and as T = a + b N, whose R^2 say
which of log N and N it follows more closely over the sizes measured.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy import stats

GROWTH_FIELDS = ("mechanism", "rho", "sizes", "n_min", "n_max", "alpha", "alpha_low", "alpha_high", "r2_log",
                 "r2_linear", "grows", "censored_max")


def growth_fit(n, t) -> dict:
    """The fits of consensus times `t` over swarm sizes `n` (at least three finite points):
    alpha with its 95 % interval (t distribution), the R^2 of T against ln N and against
    N, and the verdict: "no growth" where the interval holds 0, else "closer to log N" or
    "closer to N", whichever fit is the better."""
    n, t = np.asarray(n, float), np.asarray(t, float)
    ok = np.isfinite(t) & (t > 0)
    n, t = n[ok], t[ok]
    if len(np.unique(n)) < 3:
        raise ValueError(f"a growth fit needs at least three swarm sizes with a consensus time, got {len(n)}")
    power = stats.linregress(np.log(n), np.log(t))
    half = stats.t.ppf(0.975, len(n) - 2) * power.stderr
    r2_log = stats.linregress(np.log(n), t).rvalue ** 2
    r2_lin = stats.linregress(n, t).rvalue ** 2
    low, high = power.slope - half, power.slope + half
    grows = "no growth" if low <= 0 <= high else ("closer to log N" if r2_log >= r2_lin else "closer to N")
    return dict(sizes=len(n), n_min=int(n.min()), n_max=int(n.max()), alpha=float(power.slope),
                alpha_low=float(low), alpha_high=float(high), r2_log=float(r2_log), r2_linear=float(r2_lin),
                grows=grows)


def by_size(rows: list[dict]) -> dict:
    """{(mechanism, rho*): (sizes, mean T_N, censored share)} of sweep rows (sweep.csv's,
    over n_robots at fixed other axes), each a list over the sizes in ascending order: T_N
    the two colours' means averaged, censored the share of runs without a consensus (their
    T_N is not in the mean)."""
    cells = defaultdict(lambda: defaultdict(list))
    for r in rows:
        cells[(r["mechanism"], float(r["rho"]))][int(r["n_robots"])].append(r)
    out = {}
    for key, sizes in cells.items():
        n = sorted(sizes)
        out[key] = (n, [float(np.mean([float(r["mean_consensus_time"]) for r in sizes[k]])) for k in n],
                    [float(1 - np.mean([float(r["consensus_fraction"]) for r in sizes[k]])) for k in n])
    return out


def growth_rows(rows: list[dict]) -> list[dict]:
    """One row per (mechanism, rho*) of sweep rows: `growth_fit` of the mean consensus
    time over the sizes (`by_size`), and the largest censored share at any size. Rules
    with fewer than three sizes that reached a consensus are left out."""
    out = []
    for (mech, rho), (n, t, censored) in by_size(rows).items():
        try:
            fit = growth_fit(n, t)
        except ValueError:  # too few sizes with a consensus time
            continue
        out.append(dict(mechanism=mech, rho=rho, **fit, censored_max=max(censored)))
    return out
