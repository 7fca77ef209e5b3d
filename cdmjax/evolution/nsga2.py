"""NSGA-II (Deb, Pratap, Agarwal and Meyarivan 2002) over arrays, for minimised objectives:
non-dominated sorting, crowding distance, binary tournaments, elitist survival, and the
variation of two representations (bit strings, real vectors in bounds).

Written here rather than taken from pymoo: pymoo's algorithm state is a graph of Python
objects that a resumed run would unpickle, which ties a checkpoint to pymoo's version;
this state is two arrays (genomes and their objectives), saved and restored like an
evolution checkpoint, and the selection is a few dozen lines of NumPy beside one kernel
call per generation that evaluates every genome.
"""

from __future__ import annotations

import numpy as np


def _clean(objectives) -> np.ndarray:
    """(P, M) float objectives, NaN as +inf (a value never measured is the worst)."""
    f = np.array(objectives, float)
    if f.ndim != 2:
        raise ValueError(f"objectives are (population, objectives), got shape {f.shape}")
    f[np.isnan(f)] = np.inf
    return f


def dominates(a, b) -> bool:
    """a is no worse than b in every objective and better in one (minimised)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return bool(np.all(a <= b) and np.any(a < b))


def non_dominated_ranks(objectives, violation=None) -> np.ndarray:
    """(P,) int front of each row: 0 for the non-dominated rows, 1 for the rows that only
    front 0 dominates, and so on (identical rows share a front). With `violation` (P,)
    >= 0 (how far a row breaks its constraints, 0 where it keeps them), Deb's
    constrained domination: a feasible row beats every infeasible one, of two infeasible
    rows the smaller violation wins, and feasible rows compare by their objectives."""
    f = _clean(objectives)
    dom = np.all(f[:, None] <= f[None], axis=-1) & np.any(f[:, None] < f[None], axis=-1)  # dom[i, j]: i beats j
    if violation is not None:
        v = np.asarray(violation, float)
        ok = v <= 0
        feasible_beats = ok[:, None] & ~ok[None]
        smaller_violation = ~ok[:, None] & ~ok[None] & (v[:, None] < v[None])
        dom = np.where(ok[:, None] & ok[None], dom, feasible_beats | smaller_violation)
    beaten_by = dom.sum(axis=0)
    ranks = np.full(len(f), -1)
    rank = 0
    while np.any(ranks < 0):
        front = np.flatnonzero((beaten_by == 0) & (ranks < 0))
        ranks[front] = rank
        beaten_by = beaten_by - dom[front].sum(axis=0)
        rank += 1
    return ranks


def crowding_distance(objectives, ranks) -> np.ndarray:
    """(P,) crowding distance of each row within its front: per objective, the gap between
    its two neighbours in that front divided by the front's range, summed; the rows at
    either end of an objective get infinity (an objective without range adds nothing
    but its ends)."""
    f, ranks = _clean(objectives), np.asarray(ranks)
    dist = np.zeros(len(f))
    for r in np.unique(ranks):
        members = np.flatnonzero(ranks == r)
        for m in range(f.shape[1]):
            order = members[np.argsort(f[members, m], kind="stable")]
            dist[order[0]] = dist[order[-1]] = np.inf
            lo, hi = f[order[0], m], f[order[-1], m]
            span = hi - lo if np.isfinite(lo) and np.isfinite(hi) else np.inf
            if len(order) > 2 and np.isfinite(span) and span > 0:
                dist[order[1:-1]] += (f[order[2:], m] - f[order[:-2], m]) / span
    return dist


def survivors(objectives, n: int, violation=None) -> np.ndarray:
    """Indices of the n rows NSGA-II keeps: the first row of each objective vector (and
    violation) before any copy of one, each group by front (constrained, with
    `violation`), then by crowding distance among the first rows (larger first), then by
    index; in that order. Copies last: an objective vector many genomes share (a network
    that always answers White) would otherwise fill the population, its copies being
    non-dominated by each other."""
    f = _clean(objectives)
    v = np.zeros(len(f)) if violation is None else np.asarray(violation, float)
    first = np.zeros(len(f), bool)
    first[np.unique(np.column_stack([f, v]), axis=0, return_index=True)[1]] = True
    ranks = non_dominated_ranks(f, violation)
    crowd = np.full(len(f), -np.inf)
    crowd[first] = crowding_distance(f[first], ranks[first])
    order = np.lexsort((np.arange(len(ranks)), -crowd, ranks, ~first))
    return order[:n]


def tournament(rng: np.random.Generator, ranks, crowd, n: int) -> np.ndarray:
    """n parents, each the better of two rows drawn uniformly: the lower front, then the
    larger crowding distance, then the first drawn."""
    ranks, crowd = np.asarray(ranks), np.asarray(crowd)
    a, b = rng.integers(0, len(ranks), (2, n))
    b_wins = (ranks[b] < ranks[a]) | ((ranks[b] == ranks[a]) & (crowd[b] > crowd[a]))
    return np.where(b_wins, b, a)


def vary_bits(rng: np.random.Generator, parents: np.ndarray, flip: float | None = None) -> np.ndarray:
    """Children of bit strings (P, D) 0/1, child i of parents i and i + 1 (cyclically):
    uniform crossover (each bit from either parent with probability 1/2), then each bit
    flipped with probability `flip` (default 1 / D)."""
    p = np.asarray(parents).astype(np.int8)
    n, d = p.shape
    flip = 1.0 / d if flip is None else flip
    children = np.where(rng.random((n, d)) < 0.5, p, np.roll(p, -1, axis=0))
    return (children ^ (rng.random((n, d)) < flip)).astype(np.int8)


def vary_reals(rng: np.random.Generator, parents: np.ndarray, low: float, high: float, eta_c: float = 15.0,
               eta_m: float = 20.0, mutate: float | None = None) -> np.ndarray:
    """Children of real vectors (P, D) in [low, high], child i of parents i and i + 1
    (cyclically): simulated binary crossover (spread index eta_c, every gene; one of the
    pair's two mirrored children, drawn) and polynomial mutation (index eta_m, each gene
    with probability `mutate`, default 1 / D), clipped to the bounds."""
    p = np.asarray(parents, float)
    n, d = p.shape
    mutate = 1.0 / d if mutate is None else mutate
    mates = np.roll(p, -1, axis=0)
    u = rng.random((n, d))
    beta = np.where(u <= 0.5, (2 * u) ** (1 / (eta_c + 1)), (1 / (2 * (1 - u))) ** (1 / (eta_c + 1)))
    side = np.where(rng.random((n, d)) < 0.5, -1.0, 1.0)
    children = 0.5 * (p + mates) + side * beta * 0.5 * (mates - p)
    v = rng.random((n, d))
    delta = np.where(v < 0.5, (2 * v) ** (1 / (eta_m + 1)) - 1, 1 - (2 * (1 - v)) ** (1 / (eta_m + 1)))
    children = children + (rng.random((n, d)) < mutate) * delta * (high - low)
    return np.clip(children, low, high)


def next_generation(genomes, objectives, children, child_objectives, violation=None, child_violation=None):
    """Elitist survival: of the parents and children together, the len(genomes) that
    `survivors` keeps: (genomes, objectives, violation or None)."""
    all_g = np.concatenate([np.asarray(genomes), np.asarray(children)])
    all_f = np.concatenate([_clean(objectives), _clean(child_objectives)])
    all_v = None if violation is None else np.concatenate([np.asarray(violation, float),
                                                            np.asarray(child_violation, float)])
    keep = survivors(all_f, len(genomes), all_v)
    return all_g[keep], all_f[keep], None if all_v is None else all_v[keep]


def offspring(rng: np.random.Generator, genomes, objectives, representation: str, low: float = -1.0,
              high: float = 1.0, violation=None) -> np.ndarray:
    """As many children as genomes: tournament-selected parents (constrained fronts with
    `violation`), varied by `vary_bits` ("bits") or `vary_reals` ("reals", in [low, high])."""
    ranks = non_dominated_ranks(objectives, violation)
    parents = np.asarray(genomes)[tournament(rng, ranks, crowding_distance(objectives, ranks), len(genomes))]
    if representation == "bits":
        return vary_bits(rng, parents)
    if representation == "reals":
        return vary_reals(rng, parents, low, high)
    raise ValueError(f"representation is 'bits' or 'reals', got {representation!r}")
