"""How a rule's consensus time grows with the swarm size: fits over a sweep's swarm sizes.

Runs that reach no consensus within the duration are censored there. A cell's time is
therefore summarised by Kaplan-Meier (scipy.stats.ecdf on censored data): its restricted
mean to the duration (the area under the survival curve) and its median, where the
curve reaches 1/2. The mean of the runs that finished alone would understate a cell with
many censored runs.

For each rule and rho*, the restricted mean T(N) (the two colours' averaged) is fitted
three ways by least squares: a power law T = c N^alpha (alpha 0: no growth, 1: like N),
T = a + b ln N and T = a + b N; the three are compared by AIC (each has two parameters
and its error variance), the lowest the best, Akaike weights beside it.
"""

from __future__ import annotations

from collections import defaultdict

import numpy as np
from scipy import optimize, stats

GROWTH_FIELDS = ("mechanism", "rho", "time", "sizes", "n_min", "n_max", "alpha", "alpha_low", "alpha_high",
                 "aic_power", "aic_log", "aic_linear", "weight_power", "weight_log", "weight_linear", "best_fit",
                 "grows", "censored_max")


def km_summary(consensus_time, duration: float) -> dict:
    """Kaplan-Meier of a cell's consensus times (NaN: no consensus within `duration`,
    censored there): restricted_mean, the mean of min(T, duration) as the area under the
    survival curve to `duration`, and median (NaN where more than half the runs
    are censored)."""
    t = np.asarray(consensus_time, float)
    done = t[np.isfinite(t)]
    censored = int(np.sum(~np.isfinite(t)))
    if done.size == 0:
        return dict(restricted_mean=float(duration), median=float("nan"), censored=censored / t.size)
    data = stats.CensoredData(uncensored=done, right=np.full(censored, float(duration)))
    sf = stats.ecdf(data).sf
    q, p = np.asarray(sf.quantiles, float), np.asarray(sf.probabilities, float)
    # the survival curve is 1 before the first time, p[i] on [q[i], q[i + 1]), p[-1] to the duration
    edges = np.concatenate([[0.0], np.minimum(q, duration), [duration]])
    heights = np.concatenate([[1.0], p])
    restricted = float(np.sum(np.diff(edges) * heights))
    below = np.flatnonzero(p <= 0.5)
    median = float(q[below[0]]) if below.size else float("nan")
    return dict(restricted_mean=restricted, median=median, censored=censored / t.size)


def _aic(rss: float, n: int, k: int = 3) -> float:
    """AIC of a least-squares fit with Gaussian errors: k parameters, the variance one of them."""
    return float(n * np.log(max(rss, 1e-300) / n) + 2 * k)


def growth_fit(n, t) -> dict:
    """The fits of times `t` over swarm sizes `n` (at least three finite points): alpha of
    the power law with its 95 % interval (t distribution, from the fit's covariance), the
    three fits' AIC and Akaike weights, the best, and the verdict: "no growth" where
    alpha's interval holds 0, else "closest to N^alpha", "closest to log N" or "closest to
    N" by AIC."""
    n, t = np.asarray(n, float), np.asarray(t, float)
    ok = np.isfinite(t) & (t > 0)
    n, t = n[ok], t[ok]
    if len(np.unique(n)) < 3:
        raise ValueError(f"a growth fit needs at least three swarm sizes with a consensus time, got {len(n)}")
    dof = len(n) - 2
    if np.ptp(t) == 0:  # no growth at all: every fit is exact, alpha is 0
        nan = float("nan")
        return dict(sizes=len(n), n_min=int(n.min()), n_max=int(n.max()), alpha=0.0, alpha_low=0.0, alpha_high=0.0,
                    aic_power=nan, aic_log=nan, aic_linear=nan, weight_power=nan, weight_log=nan, weight_linear=nan,
                    best_fit="none", grows="no growth")
    start = stats.linregress(np.log(n), np.log(t))
    (c, alpha), cov = optimize.curve_fit(lambda x, c, a: c * x ** a, n, t, p0=(np.exp(start.intercept), start.slope),
                                         maxfev=20000)
    rss_power = float(np.sum((t - c * n ** alpha) ** 2))
    # no finite covariance (an exact fit or too few points): an interval without bounds
    stderr = float(np.sqrt(cov[1, 1])) if np.isfinite(cov[1, 1]) else np.inf
    half = stats.t.ppf(0.975, dof) * stderr if dof > 0 else np.inf
    fits = {}
    for name, x in (("log", np.log(n)), ("linear", n)):
        line = stats.linregress(x, t)
        fits[name] = float(np.sum((t - (line.intercept + line.slope * x)) ** 2))
    aic = {"power": _aic(rss_power, len(n)), "log": _aic(fits["log"], len(n)), "linear": _aic(fits["linear"], len(n))}
    best = min(aic, key=aic.get)
    rel = np.exp(-0.5 * (np.array(list(aic.values())) - aic[best]))
    weights = dict(zip(aic, rel / rel.sum()))
    low, high = alpha - half, alpha + half
    label = {"power": "closest to N^alpha", "log": "closest to log N", "linear": "closest to N"}
    grows = "no growth" if low <= 0 <= high else label[best]
    return dict(sizes=len(n), n_min=int(n.min()), n_max=int(n.max()), alpha=float(alpha), alpha_low=float(low),
                alpha_high=float(high), aic_power=aic["power"], aic_log=aic["log"], aic_linear=aic["linear"],
                weight_power=float(weights["power"]), weight_log=float(weights["log"]),
                weight_linear=float(weights["linear"]), best_fit=best, grows=grows)


def _time(r: dict) -> float:
    """A sweep row's consensus time for the fits: the Kaplan-Meier restricted mean where
    the row has it, else the mean of the runs that reached a consensus."""
    value = r.get("restricted_mean_consensus_time", "")
    return float(value) if value not in ("", None) else float(r["mean_consensus_time"])


def by_size(rows: list[dict]) -> dict:
    """{(mechanism, rho*): (sizes, T, censored share)} of sweep rows (sweep.csv's, over
    n_robots at fixed other axes), each a list over the sizes in ascending order: T the
    two colours' restricted means averaged (`_time`), censored the share of runs without
    a consensus. A size at which no run reached a consensus is left out (its restricted
    mean is the duration itself, which says nothing of the growth)."""
    cells = defaultdict(lambda: defaultdict(list))
    for r in rows:
        cells[(r["mechanism"], float(r["rho"]))][int(r["n_robots"])].append(r)
    out = {}
    for key, sizes in cells.items():
        n = [k for k in sorted(sizes) if any(float(r["consensus_fraction"]) > 0 for r in sizes[k])]
        out[key] = (n, [float(np.mean([_time(r) for r in sizes[k]])) for k in n],
                    [float(1 - np.mean([float(r["consensus_fraction"]) for r in sizes[k]])) for k in n])
    return out


def growth_rows(rows: list[dict]) -> list[dict]:
    """One row per (mechanism, rho*) of sweep rows: `growth_fit` of the time over the sizes
    (`by_size`), which time it is, and the largest censored share at any size (a size
    left out of the fit for want of any consensus counts at 1). Rules with fewer than three
    sizes that reached a consensus are left out."""
    out = []
    restricted = all(r.get("restricted_mean_consensus_time", "") not in ("", None) for r in rows)
    for (mech, rho), (n, t, _) in by_size(rows).items():
        try:
            fit = growth_fit(n, t)
        except ValueError:  # too few sizes with a consensus time
            continue
        # the censored share over every size, those left out of the fit (no consensus at all) included
        per_size = defaultdict(list)
        for r in rows:
            if r["mechanism"] == mech and float(r["rho"]) == rho:
                per_size[int(r["n_robots"])].append(1 - float(r["consensus_fraction"]))
        out.append(dict(mechanism=mech, rho=rho, time="restricted mean (Kaplan-Meier)" if restricted else "mean",
                        **fit, censored_max=max(float(np.mean(v)) for v in per_size.values())))
    return out
