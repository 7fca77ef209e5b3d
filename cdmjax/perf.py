"""Measuring the kernels' throughput (robot-steps per second): what experiments.throughput
and experiments.gpu_check print. One robot-step is one robot advanced by one step."""

from __future__ import annotations

import dataclasses
import re

import resource

import time

import jax
import numpy as np

from cdmjax import benchmark, mechanisms, reference
from cdmjax.config import get_preset, resized
from cdmjax.evolution.fitness import FitnessTask, environments, evaluate, split_by_form
from cdmjax.evolution.setup import NETWORKS, EvolutionSetup
from cdmjax.mechanisms.base import unsure_of
from cdmjax.mechanisms.network import N_GENES
from cdmjax.swarm import arena, devices, simulator
from cdmjax.swarm.spatial import Spatial

REPEATS = 3
# the largest swarm the swarm-size rows also time with all pairs (their reach test's compile grows with N^2)
ALL_PAIRS_UP_TO = 200


def cpu_model() -> str:
    """This machine's CPU as /proc/cpuinfo names it, with its widest vector extension
    (the kernels' rates differ by tens of per cent between the CPUs this project has
    been measured on); `platform.processor()` where there is no /proc/cpuinfo."""
    try:
        text = open("/proc/cpuinfo").read()
    except OSError:
        import platform
        return platform.processor() or platform.machine()
    fields = {}
    for line in text.splitlines():  # the first processor's fields
        key, _, value = line.partition(":")
        fields.setdefault(key.strip(), value.strip())
    flags = fields.get("flags", "").split()
    vector = next((v for v in ("avx512f", "avx2", "avx", "sse4_2") if v in flags), "none")
    return f"{fields.get('model name', '?')} ({vector})"


def time_best(fn, repeats: int = REPEATS):
    """(best wall time of `repeats` calls after the first, compile time): the best call is
    the one least disturbed by anything else running on the machine."""
    t0 = time.perf_counter()
    fn()
    first = time.perf_counter() - t0
    walls = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    return wall, max(0.0, first - wall)


def measure_benchmark(mechanism: str, batch: int, duration: float, preset: str, robots: int | None = None,
                      repeats: int = REPEATS, grow_arena: bool = False, neighbours: str = "auto",
                      execution=None) -> dict:
    """Benchmark kernel: one batched rollout of a hand-coded rule (optionally with another
    swarm size, in the preset's arena or, with `grow_arena`, one of the same density, and
    with the neighbour search `neighbours`, Spatial.method), under `execution` (blocks,
    devices, backend policy; default: the process's, its neighbour search replaced). The
    row counts the neighbour overflows of the last call (queries at which a run's cell
    lists were too small, so that it ran again with larger ones)."""
    p = get_preset(preset)
    if robots:
        p = resized(p, robots, fixed_arena=not grow_arena)
    execution = dataclasses.replace(execution or devices.default_execution(), spatial=Spatial(method=neighbours))
    settings = arena.make_settings(jax.random.PRNGKey(0), batch, 0.25, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    mech = mechanisms.get(mechanism)
    mp = None
    if mech.name in NETWORKS:  # one random genome per run
        mp = jax.random.uniform(jax.random.PRNGKey(3), (batch, N_GENES), minval=-2, maxval=2)
    last = {}

    def call():
        last["result"] = jax.block_until_ready(simulator.simulate(mech, settings, keys, p.config, p.params, duration,
                                                                  mech_params=mp, execution=execution))

    wall, comp = time_best(call, repeats)
    steps = batch * p.config.n_steps(duration) * p.config.n_robots
    return dict(kernel="benchmark", mechanism=mechanism, batch=batch, robots=p.config.n_robots,
                **_execution_fields(execution),
                arena_m=float(p.params.arena_size), neighbours="grid" if execution.spatial.grid(p.config.n_robots) else "all_pairs",
                neighbour_overflows=int(np.sum(np.asarray(last["result"].neighbour_overflows))), wall_s=wall,
                compile_s=comp, peak_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                robot_steps=steps, robot_steps_per_s=steps / wall, unsure_runs=unsure_runs(mech, mp, p.config))


def unsure_runs(mech, mech_params, config) -> int | None:
    """How many runs' params the mechanism's prepared form is unsure of (those runs run
    its fallback, `Mechanism.unsure`); None for a mechanism without a fallback."""
    if mech.fallback is None or mech_params is None:
        return None
    flat = jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[-1:]), mech_params)
    return int(np.sum(np.asarray(unsure_of(mech, flat, config.queue_size))))


def _execution_fields(execution) -> dict:
    """The block size and backend policy a measurement ran with."""
    e = (execution or devices.default_execution()).resolved()
    return dict(block_size=e.block_size, policy=e.policy)


def measure_evolution(population: int, runs: int, duration: float, preset: str, repeats: int = REPEATS,
                      network: str = "ann", execution=None) -> dict:
    """Evolution kernel: fitness of runs x population genomes in 6 environments each,
    driving `network` (a mechanism of evolution.setup.NETWORKS), under `execution`, as an
    evolution computes it (`fitness.split_by_form`: the unsure genomes again by the
    direct network, within the timed call)."""
    p = get_preset(preset)
    task = FitnessTask(patterns=3, rho=0.25, duration=duration, mechanism=network)
    env_keys = jax.random.split(jax.random.PRNGKey(2), runs)
    settings, keys = jax.vmap(lambda k: environments(k, task, p.config, p.params))(env_keys)
    genomes = jax.random.uniform(jax.random.PRNGKey(3), (runs, population, N_GENES), minval=-2, maxval=2)
    kernels = {form: jax.jit(lambda g, form=form: evaluate(g, settings, keys, task, p.config, p.params, execution,
                                                          form))
               for form in ("prepared", "fallback")}
    mech = mechanisms.get(network)
    unsure = np.zeros(genomes.shape[:2], bool) if mech.fallback is None else np.asarray(
        unsure_of(mech, genomes.reshape(-1, N_GENES), p.config.queue_size)).reshape(genomes.shape[:2])
    run = lambda: split_by_form(genomes, unsure, lambda form, g: jax.block_until_ready(kernels[form](g)))  # noqa: E731
    wall, comp = time_best(run, repeats)
    steps = runs * population * task.environments * p.config.n_steps(duration) * p.config.n_robots
    return dict(kernel="evolution", mechanism=network, batch=runs * population * task.environments,
                **_execution_fields(execution),
                population=population, runs=runs, wall_s=wall, compile_s=comp, robot_steps=steps,
                robot_steps_per_s=steps / wall,
                unsure_genomes=None if mech.fallback is None else int(unsure.sum()))


def measure_numpy(duration: float, preset: str) -> dict:
    """The NumPy reference: one swarm, HC2."""
    p = get_preset(preset)
    s = arena.make_settings(jax.random.PRNGKey(0), 1, 0.25, p.config, p.params)
    setting = {k: np.asarray(getattr(s, k))[0] for k in ("pattern", "position", "heading", "opinion", "dominant")}
    t0 = time.perf_counter()
    reference.run(setting, reference.rule_hc2, duration, p.config, p.params, stop_early=False)
    wall = time.perf_counter() - t0
    steps = p.config.n_steps(duration) * p.config.n_robots
    return dict(kernel="numpy", mechanism="hc2", batch=1, wall_s=wall, compile_s=0.0, robot_steps=steps,
                robot_steps_per_s=steps / wall)


def projection(bench_rate: float, evo_rate: float, preset: str) -> dict:
    """Projected seconds of the paper's full protocol (the defaults of EvolutionSetup and
    benchmark.Protocol, the paper's rules and difficulties) at the given rates."""
    c = get_preset(preset).config
    s, p = EvolutionSetup(), benchmark.Protocol()
    evo_steps = s.runs * s.generations * s.population * 2 * s.patterns * c.n_steps(s.duration) * c.n_robots
    cells = len(benchmark.PAPER_MECHANISMS) * len(benchmark.PAPER_DIFFICULTIES) * len(benchmark.DOMINANTS)
    bench_steps = cells * p.settings * c.n_steps(p.duration) * c.n_robots
    return dict(evolution_robot_steps=evo_steps, evolution_s=evo_steps / evo_rate,
                benchmark_robot_steps_full_length=bench_steps, benchmark_s_full_length=bench_steps / bench_rate)


def step_inputs(batch: int, mechanism: str = "hc2", preset: str = "paper", spatial=None):
    """(states, settings, mech_params) of `batch` swarms at their start, in the kernel's
    layout: what one `simulator.step` takes (with the same `spatial`, default Spatial())."""
    import jax.numpy as jnp

    p = get_preset(preset)
    settings = arena.make_settings(jax.random.PRNGKey(0), batch, 0.25, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    states, _, settings = simulator.start(keys, settings, p.config, p.params, spatial=spatial)
    mech = mechanisms.get(mechanism)
    mp = None
    if mech.name in NETWORKS:
        mp = mech.prepared(jnp.zeros((batch, N_GENES), jnp.float32), p.config.queue_size)
    return states, settings, mp


def step_cost(batch: int, mechanism: str = "hc2", preset: str = "paper", policy: str = "auto") -> dict:
    """XLA's cost analysis of one unblocked step of `batch` swarms, compiled for the default
    backend: flops and bytes accessed, in all and per run.

    The step is compiled alone (not inside the rollout's loop, whose body XLA's analysis
    would count once whatever its trip count). Each conditional counts as its costliest
    branch (XLA's HloCostAnalysis takes the maximum over branches for every property), so
    the figures bound a step that polls, samples the ground, broadcasts and decides all at
    once. Work linear in the batch keeps the per-run figures constant as `batch` grows.
    Only the step is compiled (its inputs are shapes), so a large batch costs no memory.
    """
    import jax.numpy as jnp

    p, mech = get_preset(preset), mechanisms.get(mechanism)
    states, settings, mp = jax.eval_shape(lambda: step_inputs(batch, mechanism, preset))  # shapes only
    fn = jax.jit(lambda s, t, st, m: simulator.step(s, t, st, m, mech, p.config, p.params, policy=policy))
    compiled = fn.lower(states, jnp.int32(0), settings, mp).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else cost
    flops, bytes_ = float(cost.get("flops", 0.0)), float(cost.get("bytes accessed", 0.0))
    return dict(batch=batch, mechanism=mechanism, policy=policy, flops=flops, bytes_accessed=bytes_,
                flops_per_run=flops / batch, bytes_per_run=bytes_ / batch,
                host_round_trips=host_round_trips(compiled.as_text()))


# A step index of each event set of the paper's schedule (a poll every 3 steps, a ground
# sample every 4, a broadcast round every 20): none, the poll, the ground sample, the
# ground sample and the broadcast round.
EVENT_STEPS = {"none": 1, "poll": 3, "ground": 4, "ground_and_round": 20}


def step_events(robots: int, batch: int, method: str, preset: str = "paper", mechanism: str = "hc2",
                steps: int = 50, repeats: int = REPEATS) -> dict:
    """Where a step's time goes: the time of a step with each event set of EVENT_STEPS
    (`steps` steps in one jitted loop, each from the same state 200 steps into the run,
    at step indices of that event set, on one device, best of `repeats`), the time of a
    rebuild of the rays' lists alone (cell lists), and how often the lists are rebuilt
    (the share of the polls of those 200 steps that rebuilt them); each also per robot.
    Swarms of `robots` in an arena grown to the paper's density, neighbour search
    `method`."""
    import jax.numpy as jnp

    from cdmjax.swarm import neighbours

    p = resized(get_preset(preset), robots)
    schedule = tuple(steps for _, steps in p.config.periods().values())
    if schedule != (3, 4, 20):
        raise ValueError(f"step_events times the paper's schedule (a poll every 3 steps, a ground sample every 4, "
                         f"a round every 20); preset {preset!r} has {schedule}")
    spatial = Spatial(method)
    execution = devices.Execution(shard=False, block_size=None, spatial=spatial).resolved()
    settings = arena.make_settings(jax.random.PRNGKey(0), batch, 0.25, p.config, p.params)
    keys = jax.random.split(jax.random.PRNGKey(1), batch)
    states, _, st = simulator.start(keys, settings, p.config, p.params, spatial=spatial)
    mech = mechanisms.get(mechanism)
    one = jax.jit(lambda s, t: simulator.step(s, t, st, None, mech, p.config, p.params, policy=execution.policy,
                                              spatial=spatial))
    rebuilt = polls = 0
    for t in range(200):
        before = states.near
        states = one(states, jnp.int32(t))
        if t % schedule[0] == 0 and before is not None:
            polls += 1
            rebuilt += int(not np.array_equal(np.asarray(before.anchor), np.asarray(states.near.anchor)))
    # The same state every time (its lists fresh: a poll's own cost, not a rebuild's), at
    # steps of the same events (the schedule repeats every 60 steps), the whole new state
    # consumed (a sum of every leaf, in every column alike), so that nothing is left out.
    def consumed(state):
        return sum(jnp.sum(x.astype(jnp.float32)) for x in jax.tree_util.tree_leaves(state.replace(key=None)))

    loop = jax.jit(lambda s, t: jax.lax.fori_loop(
        0, steps, lambda i, acc: acc + consumed(one(s, t + 60 * i)), jnp.float32(0)))
    per_step = {}
    for name, t in EVENT_STEPS.items():
        wall, _ = time_best(lambda: jax.block_until_ready(loop(states, jnp.int32(t))), repeats)
        per_step[name] = wall / steps
    out = dict(robots=robots, batch=batch, neighbours=method, policy=execution.policy, mechanism=mechanism,
               arena_m=float(p.params.arena_size), step_s=per_step,
               step_ns_per_robot={k: v / (robots * batch) * 1e9 for k, v in per_step.items()})
    if states.near is not None:
        build = jax.jit(lambda pos: spatial.search(robots).initial_lists(pos, p.params))
        wall, _ = time_best(lambda: jax.block_until_ready(build(states.body.position)), repeats)
        out.update(rebuild_s=wall, rebuild_ns_per_robot=wall / (robots * batch) * 1e9,
                   rebuilt_share_of_polls=rebuilt / max(polls, 1),
                   # whether the timed polls kept the lists (else each rebuilt them)
                   lists_fresh=bool(neighbours.fresh(states.near, states.body.position, 0.5 * spatial.skin)))
    return out


# HLO operations that move data between the device and the host, or call back into Python
_HOST_OPS = re.compile(r"\b(?:infeed|outfeed|send|recv|send-done|recv-done)\(|custom_call_target=\"[^\"]*callback")


def host_round_trips(hlo_text: str) -> int:
    """The operations of a compiled module's HLO that go to the host and back (infeed,
    outfeed, send/recv, Python callbacks): a step should need none."""
    return len(_HOST_OPS.findall(hlo_text))
