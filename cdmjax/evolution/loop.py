"""The evolutionary loop: independent runs batched together, three jitted calls per generation.

A generation of all R runs is ask, evaluate G genomes in E environments each, tell, over
arrays of shape (R, G, ...): the R x G x E simulations form one flat batch of the
simulation kernel. The evaluation is its own compiled kernel, with the run keys and the
generation as arguments, shared by every Evolution of the same task, model and execution
(another strategy, another seed, a fresh instance, the persistent compilation cache);
ask and tell are small kernels of their own. Random keys are derived from (seed, run,
generation), so a resumed run is bit-identical to an uninterrupted one.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from evosax.algorithms.population_based.base import PopulationBasedAlgorithm
from flax import struct

from cdmjax import io, mechanisms
from cdmjax.mechanisms import networks
from cdmjax.mechanisms.base import unsure_of
from cdmjax.config import get_preset, model_record, same_model
from cdmjax.evolution import paper_ga
from cdmjax.evolution.fitness import environments, evaluate, split_by_form, window
from cdmjax.swarm import devices
from cdmjax.swarm.devices import Execution
from cdmjax.evolution.setup import NETWORKS, EvolutionSetup  # noqa: F401  (re-exported)
from cdmjax.evolution.algorithms import (EXTRA_STRATEGIES, OPEN_ES_ADAM_LEARNING_RATE, make_strategy,  # noqa: F401
                                        strategy_names)  # (re-exported)

_FIXED_ENV = 1 << 30  # fold-in tag of the environments used when they are not redrawn


@struct.dataclass
class EvolutionState:
    """The whole state between generations (what a checkpoint holds).

    Attributes:
        strategy_state: the algorithm's state, one per run (leading axis R).
        population: (R, G, D) genomes of the last evaluated generation.
        fitness: (R, G) their fitness F (maximised; the algorithm was told -F).
        generation: evaluated generations so far.
    """

    strategy_state: Any
    population: jnp.ndarray
    fitness: jnp.ndarray
    generation: jnp.ndarray


class Evolution:
    """Runs an EvolutionSetup generation by generation."""

    def __init__(self, setup: EvolutionSetup, execution: Execution | None = None, es_params=None):
        """`es_params`: the algorithm's params (default: its own defaults, e.g.
        paper_ga.Params()); `execution`: blocks and devices (never changes a result)."""
        self.setup = setup.validate()
        self.execution = execution
        preset = get_preset(setup.preset)
        self.config, self.params = preset.config, preset.params
        self.task = setup.task()
        self.es = make_strategy(setup.strategy, setup.population, setup.mutation, setup.genome_size)
        if es_params is None:
            es_params = self.es.default_params
            if setup.strategy == "paper_ga":
                es_params = es_params.replace(init_range=setup.init_range, mutation_range=setup.mutation_range)
        self.es_params = es_params
        self.population_based = isinstance(self.es, PopulationBasedAlgorithm)
        self._source_population = source_population(setup) if setup.init_from else None
        root = jax.random.PRNGKey(setup.seed)
        self.run_keys = jax.vmap(lambda r: jax.random.fold_in(root, r))(jnp.arange(setup.runs))
        # across processes (jax.distributed) every process holds the whole state; the state
        # comes out replicated over the batch mesh, as a checkpoint is restored, so that a
        # resumed run's step is the same compiled kernel as a fresh run's
        self._first, self._start = _replicated_jit(self._first_population), _replicated_jit(self._start_state)
        self._ask, self._tell = _replicated_jit(self._ask_impl), _replicated_jit(self._tell_impl)
        mech = mechanisms.get(setup.network)
        kernel = functools.partial(evaluation_kernel, self.task, self.config, setup.preset,
                                   setup.fresh_environments, self.execution)
        # one form per kernel (the split by form before launch): every genome by the
        # network's table, then the genomes whose table is unsure again by the direct network
        self._kernel = kernel("both" if mech.fallback is None else "prepared")
        self._fallback_kernel = None if mech.fallback is None else kernel("fallback")
        self._mechanism = mech

    @property
    def robot_steps_per_generation(self) -> int:
        s = self.setup
        per_level = 2 * s.patterns * sum(self.config.n_steps(d) for _, d in self.task.levels)
        return s.runs * s.population * per_level * self.config.n_robots

    def _environments(self, run_key, generation):
        return run_environments(run_key, generation, self.task, self.config, self.params,
                                self.setup.fresh_environments)

    def _evaluate(self, population, generation):
        """F (R, G) of a population (R, G, D) in the environments of `generation` (the
        shared evaluation kernel). `generation` is an int32 placed as the state's is
        (replicated over the batch mesh): placed otherwise, the first generation's call
        would compile the kernel a second time.

        A network with a fallback: every genome by its table, then the genomes whose table
        is unsure (a host round trip) again by the direct network (`fitness.split_by_form`)."""
        if self._fallback_kernel is None:
            return self._kernel(population, self.run_keys, generation)
        unsure = self._unsure(population)

        def run(form, genomes):
            if form == "prepared":
                return self._kernel(genomes, self.run_keys, generation)
            return self._fallback_kernel(devices.put_replicated(genomes), self.run_keys, generation)

        fitness = split_by_form(population, unsure, run)
        return devices.put_replicated(fitness) if unsure.any() else fitness

    def _unsure(self, population) -> np.ndarray:
        """(R, G) bool: the genomes of a population (R, G, D) whose table is unsure."""
        r, g, d = population.shape
        q = self.config.queue_size
        return np.asarray(unsure_of(self._mechanism, jnp.reshape(population, (r * g, d)), q)).reshape(r, g)

    @staticmethod
    def _gen_keys(run_keys, generation):
        return jax.vmap(lambda k: jax.random.split(jax.random.fold_in(jax.random.fold_in(k, 0), generation)))(
            run_keys)

    def _ask_impl(self, run_keys, states, generation):
        keys = self._gen_keys(run_keys, generation)
        return jax.vmap(self.es.ask, in_axes=(0, 0, None))(keys[:, 0], states, self.es_params)

    def _tell_impl(self, run_keys, states, population, fitness, generation, previous_fitness):
        if not self.setup.reevaluate_elite:
            # the elite (slot 0, paper_ga.PaperGA.ask) keeps the fitness it was selected with
            fitness = fitness.at[:, 0].set(jnp.max(previous_fitness, axis=1))
        keys = self._gen_keys(run_keys, generation)
        states, _ = jax.vmap(self.es.tell, in_axes=(0, 0, 0, 0, None))(
            keys[:, 1], population, -fitness, states, self.es_params)
        return EvolutionState(states, population, fitness, generation + 1)

    def _first_population(self, run_keys):
        # Every strategy's first generation is the same U[-r, r] population (setup.init_range,
        # r = 0.5 by default, the author's released simulator's; the same genomes for one seed whatever the
        # strategy).
        s = self.setup
        keys = self._gen_keys(run_keys, jnp.int32(0))
        init_range = getattr(self.es_params, "init_range", s.init_range)
        return jax.vmap(lambda k: paper_ga.initial_population(k, s.population, s.genome_size, init_range))(keys[:, 0])

    def _start_state(self, run_keys, pop, fitness) -> EvolutionState:
        # A population-based algorithm starts from the first generation; a
        # distribution-based one (CMA_ES, Open_ES, ...) centres its search on that
        # generation's best genome: a zero mean gives every network output 0.5 (a flat start).
        keys = self._gen_keys(run_keys, jnp.int32(0))
        if self.population_based:
            states = jax.vmap(self.es.init, in_axes=(0, 0, 0, None))(keys[:, 1], pop, -fitness, self.es_params)
        else:
            best = jnp.take_along_axis(pop, jnp.argmax(fitness, axis=1)[:, None, None], axis=1)[:, 0]
            states = jax.vmap(self.es.init, in_axes=(0, 0, None))(keys[:, 1], best, self.es_params)
        return EvolutionState(states, pop, fitness, jnp.int32(1))

    def init(self) -> EvolutionState:
        """Evaluate the first generation of every run."""
        if self.setup.init_from:
            pop = devices.put_replicated(np.asarray(self._source_population, np.float32))
        else:
            pop = self._first(self.run_keys)
        return self._start(self.run_keys, pop, self._evaluate(pop, devices.put_replicated(np.int32(0))))

    def step(self, state: EvolutionState) -> EvolutionState:
        """One more generation of every run."""
        population, states = self._ask(self.run_keys, state.strategy_state, state.generation)
        return self._tell(self.run_keys, states, population, self._evaluate(population, state.generation),
                          state.generation, state.fitness)

    def unsure_genomes(self, population: jnp.ndarray) -> np.ndarray | None:
        """(R,) how many genomes of each run's population (R, G, D) the network's prepared
        form is unsure of (each was evaluated again by the direct network:
        `Mechanism.fallback`); None for a network without a fallback."""
        if self._fallback_kernel is None:
            return None
        return self._unsure(jnp.asarray(population)).sum(axis=1)

    def evaluation_runs(self, genomes: jnp.ndarray, generation: int):
        """Every run's RunResult of one genome per evolutionary run (genomes (R, D)) in the
        environments that generation `generation` (1-based, as EvolutionState.generation)
        was evaluated in: shape (R, E) per field. fitness.swarm_fitness over E of
        late_correct_fraction (the windowed fraction of the setup's variant; the final one
        without a window) is the fitness F that genome got in that generation."""
        from cdmjax.swarm.simulator import simulate

        settings, keys = jax.vmap(self._environments, in_axes=(0, None))(self.run_keys, jnp.int32(generation - 1))
        r, e = keys.shape[:2]
        per = e // len(self.task.levels)
        parts = []
        for i, (_, duration) in enumerate(self.task.levels):  # each difficulty with its own length
            part = jax.tree_util.tree_map(lambda x: x[:, i * per:(i + 1) * per], (settings, keys))
            flat = jax.tree_util.tree_map(lambda x: x.reshape((r * per,) + x.shape[2:]), part)
            mp = jnp.repeat(jnp.asarray(genomes, jnp.float32), per, axis=0)
            res = simulate(mechanisms.get(self.setup.network), flat[0], flat[1], self.config, self.params, duration,
                           mech_params=mp, execution=self.execution,
                           late_window=window(self.task, duration))
            parts.append(jax.tree_util.tree_map(lambda x: np.asarray(x).reshape((r, per) + x.shape[1:]), res))
        return parts[0] if len(parts) == 1 else jax.tree_util.tree_map(lambda *x: np.concatenate(x, axis=1), *parts)

    def state_template(self) -> EvolutionState:
        """Shapes and dtypes of the state, without computing it (for restoring checkpoints)."""
        s = self.setup
        pop = jax.ShapeDtypeStruct((s.runs, s.population, s.genome_size), jnp.float32)
        fitness = jax.ShapeDtypeStruct((s.runs, s.population), jnp.float32)
        return jax.eval_shape(self._start_state, self.run_keys, pop, fitness)

    def best_individuals(self, state: EvolutionState) -> list[dict]:
        """The best genome of each run's last evaluated generation."""
        fit = np.asarray(state.fitness)
        pop = np.asarray(state.population)
        out = []
        for r in range(fit.shape[0]):
            i = int(np.argmax(fit[r]))
            out.append(dict(run=r, fitness=float(fit[r, i]), generation=int(state.generation), genome=pop[r, i]))
        return out


def run_environments(run_key, generation, task, config, params, fresh: bool):
    """The settings and run keys one run evaluates its genomes in at `generation`
    (0-based): redrawn each generation, or one set for the whole run (`fresh` False)."""
    tag = jnp.where(fresh, generation, _FIXED_ENV)
    return environments(jax.random.fold_in(jax.random.fold_in(run_key, 1), tag), task, config, params)


@functools.lru_cache(maxsize=64)
def evaluation_kernel(task, config, preset: str, fresh: bool, execution, form: str = "both"):
    """The jitted evaluation F (R, G) of (population (R, G, D), run keys (R,), generation),
    one per (task, model, execution, form: `fitness.form_of`): every Evolution of the same
    task and model shares it, whatever its strategy and seed. The model's numbers are the
    preset's, constants of the kernel; the run keys and the generation are its arguments."""
    params = get_preset(preset).params

    def run(population, run_keys, generation):
        settings, keys = jax.vmap(lambda k: run_environments(k, generation, task, config, params, fresh))(run_keys)
        return evaluate(population, settings, keys, task, config, params, execution, form)

    return _replicated_jit(run)


def _replicated_jit(fn):
    """`fn` jitted with its outputs whole in every process (jax.distributed) and replicated
    over the batch mesh, as a restored checkpoint is placed."""
    return jax.jit(lambda *args: devices.gather_results(fn(*args)), out_shardings=devices.replicated())


def source_population(setup: EvolutionSetup) -> np.ndarray:
    """The last population (R, G, D) of the evolution checkpoint `setup.init_from`;
    ValueError if it is missing or was not run with this setup's runs, population and
    strategy."""
    path = Path(setup.init_from)
    if not path.exists():
        raise FileNotFoundError(f"init_from: no checkpoint at {path}")
    try:
        with np.load(path) as z:
            saved = saved_setup(json.loads(str(z["setup"])))
    except Exception as e:
        raise ValueError(f"init_from: {path} is not a readable evolution checkpoint ({type(e).__name__})") from None
    for name in ("runs", "population", "strategy"):
        if saved[name] != getattr(setup, name):
            raise ValueError(f"init_from: {path} was run with {name} {saved[name]!r}, this setup has "
                             f"{getattr(setup, name)!r}")
    source_network = saved.get("network", EvolutionSetup.network)
    have, want = networks.genome_size(source_network), networks.genome_size(setup.network)
    if have != want:
        raise ValueError(f"init_from: {path} evolved the network {source_network!r} ({have} genes); this setup's "
                         f"{setup.network!r} has {want}: a start population needs genomes of that size")
    known = {f.name for f in dataclasses.fields(EvolutionSetup)}
    source = Evolution(EvolutionSetup(**{k: v for k, v in saved.items() if k in known}))
    state, _ = load_checkpoint(path, source)
    return np.asarray(state.population, np.float32)


def save_checkpoint(path, state: EvolutionState, setup: EvolutionSetup, log_rows: list[dict]) -> None:
    """Atomically write the whole evolution state, the setup and the log so far."""
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {f"leaf_{i:04d}": np.asarray(x) for i, x in enumerate(leaves)}
    io.atomic_write_npz(path, setup=np.array(json.dumps(dataclasses.asdict(setup))),
                        model=np.array(json.dumps(model_record(get_preset(setup.preset)))),
                        log=np.array(json.dumps(log_rows)), **arrays)


def saved_setup(saved: dict) -> dict:
    """A setup dict read from a checkpoint, with fields it predates set to their defaults.

    A checkpoint written before a setup field existed was computed with that field's
    default (new fields are added only with defaults that reproduce the old behaviour),
    so it resumes under the defaults. Unknown fields are kept, so that they mismatch.
    """
    return json.loads(json.dumps({**dataclasses.asdict(EvolutionSetup()), **saved}))  # tuples as lists


def load_checkpoint(path, evolution: Evolution) -> tuple[EvolutionState, list[dict]]:
    """Restore a checkpoint written for the same setup; ValueError if the setup differs."""
    if not Path(path).exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        z = np.load(path)
        files = set(z.files)
    except Exception as e:  # truncated, not a zip, not npz
        raise ValueError(f"{path} is not a readable checkpoint ({type(e).__name__})") from None
    if not {"setup", "log"} <= files:
        z.close()
        raise ValueError(f"{path} is not an evolution checkpoint (no setup/log)")
    with z:
        try:
            saved = saved_setup(json.loads(str(z["setup"])))
        except Exception as e:
            raise ValueError(f"{path} holds an unreadable setup ({type(e).__name__})") from None
        now = json.loads(json.dumps(dataclasses.asdict(evolution.setup)))  # tuples as the JSON's lists
        # the generation count may grow (continue a finished run); nothing else may change
        if {k: v for k, v in saved.items() if k != "generations"} != {k: v for k, v in now.items() if k != "generations"}:
            raise ValueError(f"checkpoint {path} was written for another setup: {saved}")
        try:
            model = json.loads(str(z["model"])) if "model" in files else None
        except Exception as e:
            raise ValueError(f"{path} holds an unreadable model record ({type(e).__name__})") from None
        if not same_model(model, get_preset(evolution.setup.preset)):
            raise ValueError(f"checkpoint {path} was computed with another model than today's "
                             f"{evolution.setup.preset!r} preset (a default changed since); start a new --out")
        template = evolution.state_template()
        leaves, treedef = jax.tree_util.tree_flatten(template)
        restored = []
        for i, t in enumerate(leaves):
            name = f"leaf_{i:04d}"
            if name not in files or z[name].shape != t.shape:
                raise ValueError(f"{path} does not hold this setup's state ({name}: "
                                 f"{z[name].shape if name in files else 'missing'}, expected {t.shape})")
            restored.append(devices.put_replicated(np.asarray(z[name], dtype=t.dtype)))
        log_rows = json.loads(str(z["log"]))
    return jax.tree_util.tree_unflatten(treedef, restored), log_rows
