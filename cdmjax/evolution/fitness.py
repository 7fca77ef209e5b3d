"""Fitness of decision networks: by default (the paper's) the minimum, over 3 patterns and their
inverses at rho* = 0.25, of the fraction of robots correct at the end of a 200 s run.

Variants (FitnessTask.aggregate, `experiments.evolve --fitness`): "min" (the paper's),
"mean" (the mean over the evaluations instead of the minimum), "late" and "late-mean"
(the fraction correct averaged over the last `late_window` seconds of each run instead of
its last step, then the minimum or the mean), "area" and "area-mean" (the fraction
correct averaged over the whole run, the area under its curve over the duration: a
swarm that is right sooner scores more). `difficulties` evaluates at several rho*
(P patterns and their inverses each), with an evaluation length per difficulty.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from cdmjax import mechanisms
from cdmjax.swarm import arena
from cdmjax.swarm.arena import WHITE, Setting
from cdmjax.config import ModelParams, SimConfig
from cdmjax.swarm.devices import Execution
from cdmjax.swarm.simulator import simulate


@struct.dataclass
class FitnessTask:
    """Static description of the evaluation (shapes and counts).

    Attributes:
        patterns: random White-dominant patterns per evaluation (each also run inverted).
        rho: task difficulty rho* of the evaluation patterns.
        duration: seconds per evaluation.
        aggregate: how a genome's F combines its evaluations: "min" (the paper's) or "mean".
        mechanism: the registered network mechanism the genomes drive ("ann", or a
            variant such as "ann_half_empty").
    """

    patterns: int = struct.field(pytree_node=False, default=3)
    rho: float = struct.field(pytree_node=False, default=0.25)
    duration: float = struct.field(pytree_node=False, default=200.0)
    aggregate: str = struct.field(pytree_node=False, default="min")
    mechanism: str = struct.field(pytree_node=False, default="ann")
    difficulties: tuple = struct.field(pytree_node=False, default=())
    durations: tuple = struct.field(pytree_node=False, default=())
    late_window: float = struct.field(pytree_node=False, default=50.0)

    @property
    def levels(self) -> tuple:
        """The (rho*, duration) of each difficulty evaluated: (rho, duration) unless
        `difficulties` is given (then `durations`, one per difficulty, or
        default_durations)."""
        if not self.difficulties:
            return ((self.rho, self.duration),)
        durations = self.durations or default_durations(self.difficulties, self.duration)
        return tuple(zip(self.difficulties, durations))

    @property
    def environments(self) -> int:
        """Evaluations per genome: 2 P per difficulty."""
        return 2 * self.patterns * len(self.levels)


# Mean consensus time of HC2 (benchmark, 1000 settings, docs/results/benchmark): the
# paper's 200 s evaluation at rho* = 0.25 is about 4 of HC2's consensus times there.
HC2_CONSENSUS_TIME = ((0.25, 50.7), (0.52, 70.4), (0.67, 88.6), (0.82, 108.1))


def default_durations(difficulties, base: float = 200.0) -> tuple:
    """Evaluation length per difficulty: `base` seconds at rho* = 0.25, scaled with HC2's
    mean consensus time at each rho* (interpolated, held beyond 0.25 and 0.82) and
    rounded to 10 s, so that every evaluation lasts as many consensus times as the
    paper's (200 s -> 200, 280, 350, 430 s at 0.25, 0.52, 0.67, 0.82). At 0.82 many
    runs of a decent rule have not converged after 200 s, so a fixed 200 s would make a
    minimum over the evaluations sit near 0 for every network."""
    xs, ys = zip(*HC2_CONSENSUS_TIME)
    return tuple(float(10 * round(base * float(np.interp(r, xs, ys)) / ys[0] / 10)) for r in difficulties)


def environments(key: jax.Array, task: FitnessTask, config: SimConfig, params: ModelParams):
    """The evaluation settings and their run keys: per difficulty, P patterns then their
    mirrors (2P), difficulty after difficulty (E = 2 P D in all). With one difficulty,
    the paper's draw; difficulty i > 0 draws from the key folded with i."""
    parts = []
    for i, (rho, _) in enumerate(task.levels):
        k = key if i == 0 else jax.random.fold_in(key, i)
        k_set, k_run = jax.random.split(k)
        white = arena.make_settings(k_set, task.patterns, rho, config, params, WHITE)
        both = jax.tree_util.tree_map(lambda w, b: jnp.concatenate([w, b]), white, arena.mirror(white))
        keys = jax.random.split(k_run, task.patterns)
        parts.append((both, jnp.concatenate([keys, keys])))
    if len(parts) == 1:
        return parts[0]
    return jax.tree_util.tree_map(lambda *x: jnp.concatenate(x), *parts)


AGGREGATES = {"min": jnp.min, "mean": jnp.mean}
# fitness variant -> (the per-run signal, the aggregate over a genome's evaluations)
VARIANTS = {"min": ("final", "min"), "mean": ("final", "mean"), "late": ("late", "min"), "late-mean": ("late", "mean"),
            "area": ("area", "min"), "area-mean": ("area", "mean")}


def window(task: FitnessTask, duration: float) -> float:
    """Seconds at the end of an evaluation of `duration` that the task's fitness averages
    the fraction correct over: 0 (the last step alone), `late_window`, or the whole run."""
    signal = VARIANTS[task.aggregate][0]
    return {"final": 0.0, "late": task.late_window, "area": duration}[signal]


def swarm_fitness(final_correct_fraction: jnp.ndarray, aggregate: str = "min") -> jnp.ndarray:
    """F of a genome from its (..., E) per-environment fractions correct: by default the
    minimum over E (the paper's), or their mean ("mean"; "late" and "late-mean" take
    the minimum and the mean of late-window fractions the same way)."""
    if aggregate not in VARIANTS:
        raise ValueError(f"unknown fitness {aggregate!r}; known: {', '.join(VARIANTS)}")
    return AGGREGATES[VARIANTS[aggregate][1]](final_correct_fraction, axis=-1)


FORMS = ("both", "prepared", "fallback")


def form_of(mechanism, form: str):
    """The mechanism a fitness kernel runs: itself ("both": for a network with a
    fallback, the form chosen per block at run time), its prepared form alone
    ("prepared", `Mechanism.without_fallback`) or its fallback ("fallback")."""
    if form not in FORMS:
        raise ValueError(f"unknown form {form!r}; known: {', '.join(FORMS)}")
    if form == "both" or mechanism.fallback is None:
        return mechanism
    return mechanism.without_fallback() if form == "prepared" else mechanism.fallback


def split_by_form(population, unsure: np.ndarray, run):
    """F (R, G) of a population (R, G, D), one form per call: `run("prepared",
    population)`, then the genomes where `unsure` (R, G) holds again by `run("fallback",
    genomes (R, M, D))`, M the most unsure genomes of a run rounded up to a power of two
    (a run with fewer repeats one), their F put in place (a NumPy array then; `run`'s
    own result where none is unsure). A genome's F does not depend on the genomes it is
    evaluated with: each run's environments are broadcast over its genomes."""
    fitness = run("prepared", population)
    if not unsure.any():
        return fitness
    counts = unsure.sum(axis=1)
    m = 1 << int(counts.max() - 1).bit_length()
    rows = np.stack([np.resize(np.flatnonzero(u), m) if u.any() else np.zeros(m, int) for u in unsure])
    again = np.asarray(run("fallback", np.take_along_axis(np.asarray(population), rows[..., None], axis=1)))
    merged = np.array(fitness)
    for r in np.flatnonzero(counts):
        merged[r, rows[r, :counts[r]]] = again[r, :counts[r]]
    return merged


def evaluate(genomes: jnp.ndarray, settings: Setting, keys: jax.Array, task: FitnessTask,
             config: SimConfig, params: ModelParams, execution: Execution | None = None,
             form: str = "both") -> jnp.ndarray:
    """Fitness F of genomes (..., D) in environments (..., E) that broadcast over genomes.

    `genomes` has batch shape S + (G,) and `settings`/`keys` batch shape S + (E,), for any
    leading S (e.g. independent runs). Every (genome, environment) pair is one run of
    one flat jitted batch; returns F of shape S + (G,). `form`: which of the network's
    forms runs (`form_of`); a genome's F is the same under each form its table is sure
    of, and under "both" and "fallback" whatever its table.
    """
    lead, nl = genomes.shape[:-2], genomes.ndim - 2
    g, d = genomes.shape[-2:]
    e = keys.shape[nl]

    def per_genome(x):  # (S, E, ...) -> (S * G * E, ...)
        x = jnp.broadcast_to(jnp.expand_dims(x, nl), lead + (g,) + x.shape[nl:])
        return x.reshape((-1,) + x.shape[nl + 2:])

    per_level = task.environments // len(task.levels)
    if e != task.environments:
        raise ValueError(f"the environments hold {e} evaluations, the task {task.environments}")
    flat_genomes = jnp.broadcast_to(genomes[..., :, None, :], lead + (g, per_level, d)).reshape(-1, d)
    fractions = []
    for i, (_, duration) in enumerate(task.levels):  # one call per difficulty: its own length
        sl = lambda x: jax.lax.slice_in_dim(x, i * per_level, (i + 1) * per_level, axis=nl)
        s_i, k_i = jax.tree_util.tree_map(sl, settings), sl(keys)
        res = simulate(form_of(mechanisms.get(task.mechanism), form), jax.tree_util.tree_map(per_genome, s_i),
                       per_genome(k_i),
                       config, params, duration, mech_params=flat_genomes, execution=execution,
                       late_window=window(task, duration))
        frac = res.late_correct_fraction  # equal to final_correct_fraction without a window
        fractions.append(frac.reshape(lead + (g, per_level)))
    return swarm_fitness(fractions[0] if len(fractions) == 1 else jnp.concatenate(fractions, axis=-1), task.aggregate)
