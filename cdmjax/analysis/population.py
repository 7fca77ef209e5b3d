"""Every converged network of a set of evolutions, and what its share says of the paper's counts.

An evolution's last population holds many genomes at the top fitness: each is a
network the paper's "best individual of the last generation" could have been. Networks
with the same decision table are the same rule (`network.sure_table`), so a run's
converged genomes reduce to its distinct tables, each with its number of copies.

The claim counted is the paper's: a network is more accurate than VM and MR at a
difficulty when, in both colours, its E_N exceeds the higher of theirs; a tie at the
ceiling (the network and the better rule both at E_N = 1) counts as meeting it, since no
rule can be more accurate than all of its runs.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

from cdmjax.mechanisms.table import input_rows, table_index, unpack


def beats(e, best):
    """E_N `e` more accurate than the better rule's `best` (elementwise): above it, or
    both at 1 (the tie at the ceiling counted as met)."""
    e, best = np.asarray(e, float), np.asarray(best, float)
    return (e > best) | ((e == 1.0) & (best == 1.0))


def more_accurate(e_net: np.ndarray, e_vm: np.ndarray, e_mr: np.ndarray) -> np.ndarray:
    """Whether each network (E_N of shape (..., 2): the two colours) is more accurate than
    VM and MR (E_N (2,) each) in both colours, with ties at E_N = 1 counted as met."""
    best = np.maximum(np.asarray(e_vm, float), np.asarray(e_mr, float))
    return np.all(beats(e_net, best), axis=-1)


def run_shares(hits: np.ndarray, copies: np.ndarray, run: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(runs, shares): each run's share of converged genomes (copies counted) whose
    network meets the claim: the probability that a converged genome drawn at random
    from that run, as its best individual, meets it."""
    runs = np.unique(run)
    shares = np.array([np.sum(copies[run == r] * hits[run == r]) / np.sum(copies[run == r]) for r in runs])
    return runs, shares


def two_level_bootstrap(hits: np.ndarray, copies: np.ndarray, run: np.ndarray, draws: int = 10000,
                        seed: int = 0) -> np.ndarray:
    """(draws,) pooled shares (the mean of the run shares) of a two-level bootstrap: the
    runs drawn with replacement, then each drawn run's converged genomes drawn with
    replacement (a multinomial over its distinct networks, by copies)."""
    rng = np.random.default_rng(seed)
    runs = np.unique(run)
    members = [(hits[run == r].astype(float), copies[run == r].astype(float)) for r in runs]
    out = np.empty(draws)
    for i in range(draws):
        picked = rng.integers(0, len(runs), len(runs))
        total = 0.0
        for j in picked:
            h, c = members[j]
            n = int(c.sum())
            counts = rng.multinomial(n, c / n)
            total += np.dot(counts, h) / n
        out[i] = total / len(runs)
    return out


def predictive_at_least(k: int, n: int, share_draws: np.ndarray) -> float:
    """P(at least k of n new runs' networks meet the claim), integrated over the share's
    uncertainty (its bootstrap draws): the mean of Binomial(n, p).sf(k - 1) over them."""
    return float(np.mean(stats.binom.sf(k - 1, n, np.clip(share_draws, 0.0, 1.0))))


def beta_binomial_at_least(k: int, n: int, share_draws: np.ndarray) -> float:
    """The same probability under a Beta distribution of the share with the draws' mean
    and variance (beta-binomial), a parametric check of `predictive_at_least`."""
    m, v = float(np.mean(share_draws)), float(np.var(share_draws))
    if v <= 0 or not 0 < m < 1:
        return float(stats.binom.sf(k - 1, n, m))
    nu = m * (1 - m) / v - 1
    if nu <= 0:
        raise ValueError(f"the draws' variance {v:.3g} is too large for a Beta of mean {m:.3g}")
    return float(stats.betabinom.sf(k - 1, n, m * nu, (1 - m) * nu))


def plug_in_at_least(k: int, n: int, share: float) -> float:
    """P(at least k of n) with the share's point estimate plugged in (what the predictive
    probability replaces; shown beside it)."""
    return float(stats.binom.sf(k - 1, n, share))


def table_features(table, queue_max: int) -> dict:
    """What a decision table does where the evaluation at rho* = 0.25 hardly selects:
    lean: inputs with a non-empty queue decided White for both the input and its colour
    mirror ((|Q|, k, g, o) -> (|Q|, |Q| - k, 1 - g, 1 - o)) minus those decided Black for
    both, each input counted (so each such pair twice), as `shap_analysis.colour_asymmetry`;
    tie_follows_ground: of the 4 full-queue ties (k = |Q|max / 2, every g, o), how many
    are decided by the ground sensor (decision = g); tie_white: how many are White."""
    rows = input_rows(queue_max)
    dec = unpack(table, len(rows))
    lean = 0
    for size, white, g, o in rows:
        if size == 0:
            continue
        mirror = table_index(size, size - white, 1 - g, 1 - o)
        here = table_index(size, white, g, o)
        lean += int(dec[here] == 1 and dec[mirror] == 1) - int(dec[here] == 0 and dec[mirror] == 0)
    ties = [(g, o, dec[table_index(queue_max, queue_max // 2, g, o)]) for g in (0, 1) for o in (0, 1)]
    return dict(lean=lean, tie_follows_ground=sum(d == g for g, _, d in ties), tie_white=sum(d for *_, d in ties))


def cluster_bootstrap_difference(values: np.ndarray, hits: np.ndarray, run: np.ndarray, draws: int = 5000,
                                 seed: int = 0) -> tuple[float, float, float]:
    """The mean of `values` over distinct networks that meet the claim minus over those that
    do not, with a 95 % interval from resampling whole runs (networks of one run are not
    independent): (difference, low, high); NaN where a draw lacks one of the groups."""
    rng = np.random.default_rng(seed)
    values, hits = np.asarray(values, float), np.asarray(hits, bool)

    def diff(mask_v, mask_h):
        if mask_h.all() or not mask_h.any():
            return np.nan
        return mask_v[mask_h].mean() - mask_v[~mask_h].mean()

    point = diff(values, hits)
    runs = np.unique(run)
    index = [np.flatnonzero(run == r) for r in runs]
    boot = []
    for _ in range(draws):
        idx = np.concatenate([index[j] for j in rng.integers(0, len(runs), len(runs))])
        boot.append(diff(values[idx], hits[idx]))
    boot = np.asarray(boot)
    boot = boot[np.isfinite(boot)]
    if boot.size == 0:
        return point, np.nan, np.nan
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return float(point), float(lo), float(hi)
