"""Evolution strategies compared on one budget: best-F curves and evaluations to a threshold.

Input: each strategy's evolution log (rows run, generation, best_fitness, ... as
experiments.evolve writes them; the runs of one log are the seeds). A "fitness
evaluation" is one genome's F (2P simulations at each difficulty); generation g of a
population of G genomes has used g * G of them, the initial generation included.
"""

from __future__ import annotations

import numpy as np

THRESHOLD = 0.95  # "reaches F >= 0.95": the budget comparison's criterion


def best_matrix(log_rows: list[dict]) -> np.ndarray:
    """(runs, generations) best F of each run's generations 1..G (ValueError on a gap)."""
    runs = sorted({int(r["run"]) for r in log_rows})
    gens = sorted({int(r["generation"]) for r in log_rows})
    if not runs or gens != list(range(1, len(gens) + 1)):
        raise ValueError("a log must hold generations 1..G of every run")
    out = np.full((len(runs), len(gens)), np.nan)
    for r in log_rows:
        out[runs.index(int(r["run"])), int(r["generation"]) - 1] = float(r["best_fitness"])
    if np.isnan(out).any():
        raise ValueError("a log must hold generations 1..G of every run")
    return out


def evaluations_to_reach(best: np.ndarray, population: int, threshold: float = THRESHOLD) -> np.ndarray:
    """Per run: fitness evaluations used when its best F first reached `threshold`
    (generation g -> g * population), inf when it never did."""
    hit = best >= threshold
    first = np.where(hit.any(axis=1), hit.argmax(axis=1) + 1, 0)
    return np.where(first > 0, first * population, np.inf).astype(float)


def running_mean(best: np.ndarray, window: int) -> np.ndarray:
    """(runs, G - window + 1): the mean best F of generations g - window + 1 .. g, for
    g = window .. G (column 0 is generation `window`)."""
    c = np.cumsum(np.pad(best, ((0, 0), (1, 0))), axis=1)
    return (c[:, window:] - c[:, :-window]) / window


def evaluations_to_sustain(best: np.ndarray, population: int, threshold: float = THRESHOLD,
                           window: int = 10) -> np.ndarray:
    """Per run: fitness evaluations used when the mean best F of its last `window`
    generations first reached `threshold` (a single lucky generation does not count:
    each generation meets new evaluation worlds); inf when it never did. A run shorter
    than `window` is averaged over all its generations."""
    window = min(window, best.shape[1])
    return evaluations_to_reach(running_mean(best, window), population, threshold) + (window - 1) * population


def summary_row(name: str, best: np.ndarray, population: int, threshold: float = THRESHOLD,
                tail: int = 10) -> dict:
    """One strategy's line: seeds, how many reached the threshold, the median evaluations
    to reach it (inf when half the seeds or more never did), the same for the mean best F
    of `tail` generations in a row, and the best F of the last generation and averaged
    over the last `tail` (median over seeds)."""
    ev = evaluations_to_reach(best, population, threshold)
    sus = evaluations_to_sustain(best, population, threshold, tail)
    return dict(strategy=name, seeds=best.shape[0], generations=best.shape[1], population=population,
                evaluations=best.shape[1] * population, threshold=threshold,
                reached=int(np.isfinite(ev).sum()), median_evaluations_to_reach=float(np.median(ev)),
                min_evaluations_to_reach=float(ev.min()), max_evaluations_to_reach=float(ev.max()),
                sustained=int(np.isfinite(sus).sum()), median_evaluations_to_sustain=float(np.median(sus)),
                min_evaluations_to_sustain=float(sus.min()), max_evaluations_to_sustain=float(sus.max()),
                final_best_median=float(np.median(best[:, -1])),
                tail_best_median=float(np.median(best[:, -tail:].mean(axis=1))))


def fewest_evaluations(rows: list[dict], criterion: str = "reach") -> str | None:
    """The strategy whose median evaluations to the threshold ("reach": a generation's
    best F; "sustain": its mean over the last generations) is lowest (ties: more seeds
    got there, then fewer evaluations for its slowest seed); None if none did."""
    count = "reached" if criterion == "reach" else "sustained"
    ok = [r for r in rows if np.isfinite(r[f"median_evaluations_to_{criterion}"])]
    if not ok:
        return None
    return min(ok, key=lambda r: (r[f"median_evaluations_to_{criterion}"], -r[count],
                                  r[f"max_evaluations_to_{criterion}"]))["strategy"]


def curves_figure(curves: dict, population: int, out_base, threshold: float = THRESHOLD) -> list[str]:
    """Best F per generation against fitness evaluations: median over seeds, the band
    between the lowest and highest seed; `curves` {strategy: (runs, G) best F}."""
    import matplotlib.pyplot as plt

    from cdmjax.analysis.figures import save

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for name, best in curves.items():
        x = np.arange(1, best.shape[1] + 1) * population
        (line,) = ax.plot(x, np.median(best, axis=0), label=f"{name} (median of {best.shape[0]})")
        ax.fill_between(x, best.min(axis=0), best.max(axis=0), color=line.get_color(), alpha=0.15, lw=0)
    ax.axhline(threshold, color="0.4", ls=":", lw=1)
    ax.set_xlabel("fitness evaluations (genomes evaluated)")
    ax.set_ylabel("best F of the generation")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8, loc="lower right")
    return save(fig, out_base)
