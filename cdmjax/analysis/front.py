"""The speed-accuracy front's problem: decision rules scored on shared settings and keys.

A generation's rules are evaluated in one kernel call: every rule on the same settings
and run keys of every (difficulty, dominant colour) cell of a benchmark protocol, so
that any two rules are compared paired. Two objectives, both minimised, each a mean
over the difficulties so that each weighs alike:
  - error: 1 - E_N, averaged over the colours;
  - time: mean T_N over a reference rule's mean T_N in the same cell (HC2's by
    default), so that 1.10 reads "10 % slower than the reference"; a rule that reaches
    no consensus in some cell scores infinity.
The colour bias (|E_N White - E_N Black|, its largest over the difficulties) is a
constraint (`violation`, the excess over `max_bias`), not a third objective: the target
bounds it, and a third objective would spend the population on biased rules. A
colour-symmetric rule (a decision table that answers an input and its colour mirror
with opposite colours) has no bias at all under the benchmark's paired colours (the
Black world is the White one mirrored, with the same run keys), so its Black runs are
the White runs and need not be simulated (`colours=("White",)`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from cdmjax import mechanisms
from cdmjax.benchmark import Protocol, cell_settings
from cdmjax.swarm.arena import COLOURS
from cdmjax.swarm.simulator import simulate

DIFFICULTIES = (0.25, 0.52, 0.67, 0.82)


@dataclasses.dataclass(frozen=True)
class FrontTask:
    """The cells a rule is scored on: a benchmark protocol's settings per cell at each
    difficulty and colour."""

    protocol: Protocol = Protocol(settings=100)
    difficulties: tuple = DIFFICULTIES
    colours: tuple = COLOURS
    max_bias: float = 0.03

    def cells(self) -> list[tuple[float, str]]:
        return [(rho, dom) for rho in self.difficulties for dom in self.colours]


def evaluate(mechanism: str, params, task: FrontTask) -> dict:
    """Every rule of `params` (K, ...) on every cell, in one kernel call:
    {"exit": (K, D, C, n) bool, "consensus_time": (K, D, C, n) float, NaN where none}."""
    params = jnp.asarray(params)
    k, n, cells = params.shape[0], task.protocol.settings, task.cells()
    parts = [cell_settings(task.protocol, rho, dom) for rho, dom in cells]
    settings = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *[s for s, _ in parts])
    keys = jnp.concatenate([kk for _, kk in parts])
    tile = lambda x: jnp.tile(x, (k,) + (1,) * (x.ndim - 1))  # noqa: E731  (rule-major: rule i's runs together)
    res = simulate(mechanisms.get(mechanism), jax.tree_util.tree_map(tile, settings), tile(keys),
                   task.protocol.config, task.protocol.params, task.protocol.duration,
                   mech_params=jnp.repeat(params, len(cells) * n, axis=0), early_stop=True)
    shape = (k, len(task.difficulties), len(task.colours), n)
    return {"exit": np.asarray(res.exit).reshape(shape),
            "consensus_time": np.asarray(res.consensus_time, float).reshape(shape)}


def cell_summary(runs: dict) -> tuple[np.ndarray, np.ndarray]:
    """(E_N, mean T_N) per rule and cell, each (K, D, C); T_N NaN where no run reached a
    consensus."""
    t = runs["consensus_time"]
    reached = ~np.isnan(t)
    with np.errstate(invalid="ignore"):
        mean_t = np.where(reached.any(-1), np.nansum(t, -1) / np.maximum(reached.sum(-1), 1), np.nan)
    return runs["exit"].mean(-1), mean_t


def objectives(runs: dict, reference_time: np.ndarray, max_bias: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """(F, violation): F (K, 2) the error and relative time of the module doc, violation
    (K,) the largest colour bias over the difficulties beyond `max_bias` (0 if within;
    0 with one colour only). `reference_time` (D, C): the reference rule's mean T_N."""
    e, t = cell_summary(runs)
    error = 1.0 - e.mean(axis=(1, 2))
    rel = t / np.asarray(reference_time)[None]
    time = np.where(np.isnan(rel).any(axis=(1, 2)), np.inf, np.nan_to_num(rel, nan=0.0).mean(axis=(1, 2)))
    bias = np.abs(e[:, :, 0] - e[:, :, -1]).max(axis=1) if e.shape[2] > 1 else np.zeros(len(e))
    return np.stack([error, time], axis=1), np.maximum(bias - max_bias, 0.0)
