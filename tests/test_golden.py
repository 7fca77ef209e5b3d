"""Bit-identity with the golden outputs of tests/data/golden (see make_golden.py there).

A failure here means a change altered what the kernel, the network, the fitness or the
benchmark compute. If that is intended, regenerate the goldens deliberately and say so;
they are tied to the JAX version and CPU recorded in versions.json.
"""

import json
import math
from pathlib import Path

import jax
import pytest

from cdmjax import io
from cdmjax.commands import benchmark, evolve

GOLDEN = Path(__file__).parent / "data" / "golden"
import sys  # noqa: E402

sys.path.insert(0, str(GOLDEN))
import make_golden  # noqa: E402

VERSIONS = json.loads((GOLDEN / "versions.json").read_text())
pytestmark = pytest.mark.skipif(jax.__version__ != VERSIONS["jax"],
                                reason=f"NOT CHECKED: goldens made with JAX {VERSIONS['jax']}, this is {jax.__version__}")


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_fitness_and_network_runs_are_bit_identical():
    case = json.loads((GOLDEN / "fitness.json").read_text())
    assert make_golden.fitness_of(case["genomes"]) == case["fitness"]
    got = make_golden.ann_times(case["genomes"])
    assert all(_same(a, b) for a, b in zip(got, case["consensus_time"])), (got, case["consensus_time"])


@pytest.mark.slow  # the default run's fingerprints (test_fingerprint.py) hold the benchmark kernel's outcomes
def test_benchmark_summary_is_bit_identical(tmp_path):
    assert benchmark.main(make_golden.BENCH_ARGS + ["--out", str(tmp_path / "b")]) == 0
    assert (tmp_path / "b" / "summary.csv").read_text() == (GOLDEN / "benchmark_summary.csv").read_text()


def test_evolution_log_is_bit_identical(tmp_path):
    assert evolve.main(make_golden.EVOLVE_ARGS + ["--out", str(tmp_path / "e")]) == 0
    # wall_s and unsure_genomes say how a generation was computed, not what it gave
    rows = [{k: v for k, v in r.items() if k not in ("wall_s", "unsure_genomes")}
            for r in io.read_csv(tmp_path / "e" / "log.csv")]
    assert rows == io.read_csv(GOLDEN / "evolution_log.csv")
