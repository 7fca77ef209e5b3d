"""Write the golden outputs that refactors and speed-ups must reproduce bit for bit.

    python tests/data/golden/make_golden.py        # rewrite them, deliberately

They are tied to the JAX/jaxlib version and the CPU they were made on (recorded in
versions.json): regenerate them, and say so in the commit, only when those change or
when a change of results is intended. tests/test_golden.py compares against them.
"""

from __future__ import annotations

import json
import platform
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE.parents[2]))

BENCH_ARGS = ["--mechanisms", "vm,mr,hc1,hc2", "--difficulties", "0.25,0.82", "--settings", "12",
              "--duration", "200"]
EVOLVE_ARGS = ["--runs", "2", "--population", "8", "--patterns", "2", "--duration", "40", "--generations", "3"]


def fitness_case() -> dict:
    """Genomes (four evolved ones, two random) and their F in the environments of one key."""
    from cdmjax.evolution import paper_ga
    from cdmjax.evolution.individuals import load_individuals
    from cdmjax.mechanisms.network import N_GENES

    evolved = [i["genome"] for i in load_individuals(HERE.parents[2] / "docs/results/evolution_g100")[:4]]
    rnd = np.asarray(paper_ga.initial_population(jax.random.PRNGKey(8), 2, N_GENES) * 6).tolist()
    genomes = evolved + rnd
    return dict(genomes=genomes, fitness=fitness_of(genomes), consensus_time=ann_times(genomes))


def ann_times(genomes) -> list[float]:
    """Consensus times (s, NaN: none) of each genome in 4 benchmark-like runs of 150 s."""
    from cdmjax import mechanisms
    from cdmjax.swarm import arena, simulator
    from cdmjax.config import get_preset

    p = get_preset("paper")
    s = arena.make_settings(jax.random.PRNGKey(9), 4, 0.52, p.config, p.params, "Black")
    keys = jax.random.split(jax.random.PRNGKey(10), 4)
    out = []
    for g in genomes:
        mp = jnp.broadcast_to(jnp.asarray(g, jnp.float32), (4, len(g)))
        res = simulator.simulate(mechanisms.get("ann"), s, keys, p.config, p.params, 150.0, mech_params=mp)
        out += [float(t) for t in np.asarray(res.consensus_time)]
    return out


def fitness_of(genomes) -> list[float]:
    from cdmjax.config import get_preset
    from cdmjax.evolution.fitness import FitnessTask, environments, evaluate

    p = get_preset("paper")
    task = FitnessTask(patterns=2, rho=0.25, duration=100.0)
    settings, keys = environments(jax.random.PRNGKey(7), task, p.config, p.params)
    f = evaluate(jnp.asarray(genomes, jnp.float32), settings, keys, task, p.config, p.params)
    return [float(x) for x in np.asarray(f)]


def main(out: Path = HERE) -> None:
    import tempfile

    from cdmjax import io
    from cdmjax.commands import benchmark, evolve

    with tempfile.TemporaryDirectory() as tmp:
        assert benchmark.main(BENCH_ARGS + ["--out", f"{tmp}/b"]) == 0
        (out / "benchmark_summary.csv").write_text(Path(f"{tmp}/b/summary.csv").read_text())
        assert evolve.main(EVOLVE_ARGS + ["--out", f"{tmp}/e"]) == 0
        rows = [{k: v for k, v in r.items() if k != "wall_s"} for r in io.read_csv(f"{tmp}/e/log.csv")]
        io.atomic_write_csv(out / "evolution_log.csv", rows)
    (out / "fitness.json").write_text(json.dumps(fitness_case(), indent=1) + "\n")
    (out / "versions.json").write_text(json.dumps(dict(
        jax=jax.__version__, jaxlib=jax.lib.__version__ if hasattr(jax.lib, "__version__") else None,
        machine=platform.machine(), processor=platform.processor()), indent=1) + "\n")


if __name__ == "__main__":
    import cdmjax.commands  # noqa: F401  (splits the host into devices as the commands do)

    main()
