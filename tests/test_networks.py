"""Evolvable networks beyond the paper's (cdmjax/mechanisms/networks.py): the hidden size,
a researcher's own flax module by registration, and both through evolve and benchmark."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdmjax import mechanisms
from cdmjax.commands import benchmark as benchmark_cmd, evolve
from cdmjax.evolution.setup import EvolutionSetup
from cdmjax.mechanisms import networks
from cdmjax.mechanisms.network import N_GENES
from cdmjax.mechanisms.table import table_inputs

import custom_network  # noqa: F401  (registers test_perceptron)

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

TINY = ["--runs", "1", "--population", "4", "--patterns", "1", "--duration", "8", "--generations", "2"]


def test_genome_sizes_are_the_modules_parameter_counts():
    assert networks.genome_size("ann") == N_GENES == 19
    assert networks.genome_size(networks.hidden_network(5)) == 5 * (4 + 1) + 5 + 1
    assert networks.genome_size("test_perceptron") == 4 + 1
    assert EvolutionSetup(network="ann_hidden2").validate().genome_size == 2 * 5 + 3
    with pytest.raises(ValueError, match="unknown network 'nope'"):
        EvolutionSetup(network="nope").validate()
    with pytest.raises(ValueError, match="hidden size"):
        networks.hidden_network(0)
    with pytest.raises(ValueError, match="network name"):
        mechanisms.register_network("bad name", custom_network.Perceptron())


def test_three_hidden_units_decide_as_the_papers_network():
    # ann_hidden3 is the paper's module: the same genome, the same decisions on every input
    x = table_inputs(4)
    keys = jax.random.split(jax.random.PRNGKey(0), x.size.shape[0])
    genomes = jax.random.uniform(jax.random.PRNGKey(1), (20, N_GENES), minval=-4, maxval=4)
    paper, hidden3 = mechanisms.get("ann_direct"), mechanisms.get("ann_hidden3_direct")
    for g in genomes:
        a = jax.vmap(paper.fn, in_axes=(0, 0, None))(keys, x, g)
        b = jax.vmap(hidden3.fn, in_axes=(0, 0, None))(keys, x, g)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_registered_module_decides_by_its_table_as_robot_by_robot():
    x = table_inputs(4)
    keys = jax.random.split(jax.random.PRNGKey(0), x.size.shape[0])
    table, direct = mechanisms.get("test_perceptron"), mechanisms.get("test_perceptron_direct")
    # genome (weights of w, l, g, o, then the bias: ravel's order is bias first, kernel second)
    for genome in (jnp.array([-0.3, 2.0, 0.1, 1.0, 0.5]), jnp.array([0.2, -1.0, 3.0, 0.0, -0.7])):
        by_table = jax.vmap(lambda k, xi: table(k, xi, genome))(keys, x)
        robotwise = jax.vmap(direct.fn, in_axes=(0, 0, None))(keys, x, genome)
        np.testing.assert_array_equal(np.asarray(by_table), np.asarray(robotwise))
    # a hand-worked decision: bias -0.5, weight of g = 1, the others 0: sigmoid(g - 0.5) >= 0.5
    # iff g = 1
    params = networks._NETWORKS["test_perceptron"].unravel(jnp.zeros(5))
    leaves = {k: np.asarray(v) for k, v in params["params"]["Dense_0"].items()}
    assert leaves["kernel"].shape == (4, 1) and leaves["bias"].shape == (1,)
    genome = jnp.array([-0.5, 0.0, 0.0, 1.0, 0.0])  # bias, then the kernel's (w, l, g, o)
    out = jax.vmap(direct.fn, in_axes=(0, 0, None))(keys, x, genome)
    np.testing.assert_array_equal(np.asarray(out), np.asarray(x.g >= 0.5).astype(np.int32))


def test_a_registered_module_evolves_and_benchmarks_end_to_end(tmp_path, monkeypatch):
    # the network registered by a module that only --import imports
    (tmp_path / "my_nets_e2e.py").write_text(
        "from cdmjax import mechanisms\nfrom custom_network import Perceptron\n"
        "mechanisms.register_network('test_perceptron_e2e', Perceptron(), overwrite=True)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "test_perceptron_e2e" not in mechanisms.names()
    out = tmp_path / "evo"
    assert evolve.main(TINY + ["--import", "my_nets_e2e", "--network", "test_perceptron_e2e", "--out", str(out)]) == 0
    setup = json.loads((out / "setup.json").read_text())
    best = json.loads((out / "best_individuals.json").read_text())
    assert setup["network"] == "test_perceptron_e2e" and best["n_genes"] == 5
    assert all(len(i["genome"]) == 5 for i in best["individuals"])
    # resumes under the same network, two generations more
    assert evolve.main(TINY[:-1] + ["4", "--import", "my_nets_e2e", "--network", "test_perceptron_e2e", "--out",
                                    str(out), "--resume"]) == 0
    bench = tmp_path / "bench"
    assert benchmark_cmd.main(["--import", "my_nets_e2e", "--mechanisms", "hc2", "--evolved", str(out),
                               "--settings", "8", "--duration", "20", "--difficulties", "0.52",
                               "--dominants", "White", "--out", str(bench)]) == 0
    assert "evo0" in (bench / "summary.csv").read_text()


def test_network_flags_are_checked_before_compute(tmp_path, capsys):
    assert evolve.main(TINY + ["--import", "no_such_module_here", "--out", str(tmp_path / "a")]) == 2
    assert "--import no_such_module_here" in capsys.readouterr().err
    assert evolve.main(TINY + ["--hidden", "4", "--network", "ann_table", "--out", str(tmp_path / "b")]) == 2
    assert "--hidden and --network" in capsys.readouterr().err
    assert evolve.main(TINY + ["--network", "test_nothing", "--out", str(tmp_path / "c")]) == 2
    assert "unknown network 'test_nothing'" in capsys.readouterr().err


@pytest.mark.slow  # another fitness kernel to compile; the sizes are tested above
def test_the_hidden_size_evolves_end_to_end(tmp_path):
    out = tmp_path / "h5"
    assert evolve.main(TINY + ["--hidden", "5", "--out", str(out)]) == 0
    assert json.loads((out / "setup.json").read_text())["network"] == "ann_hidden5"
    assert json.loads((out / "best_individuals.json").read_text())["n_genes"] == 31


@pytest.mark.parametrize("command", ["evolve", "benchmark", "sweep", "replay", "snapshots", "analyze", "population",
                                     "front", "table_search", "soak", "throughput"])
def test_every_command_that_names_a_rule_or_network_takes_import(command, tmp_path, capsys):
    """--import is the same flag wherever a mechanism or an evolved network is named: a
    module that registers one, imported first; one that fails is an error before compute
    (a module that registers is imported: its registration is visible after the call)."""
    import importlib

    main = importlib.import_module(f"cdmjax.commands.{command}").main
    evolved = ["--evolved", str(tmp_path / "none")] if command in ("snapshots", "analyze", "population") else []
    out = [] if command in ("soak", "throughput") else ["--out", str(tmp_path / "out")]
    # flags that fail after the import, before compute
    late = {"table_search": ["--mechanism", "no_such_rule"], "soak": ["--mechanisms", "no_such_rule"],
            "throughput": ["--import", "no_such_module_here"],
            "front": ["--start-from", str(tmp_path / "none")]}.get(command, ["--evolved", str(tmp_path / "none")])
    assert main(["--import", "no_such_module_here"] + evolved + out) == 2
    assert "--import no_such_module_here" in capsys.readouterr().err
    name = f"test_rule_import_{command}"
    (tmp_path / f"rules_{command}.py").write_text(
        "from cdmjax import mechanisms\nfrom cdmjax.mechanisms.hand_coded import hc2\n"
        f"mechanisms.register(mechanisms.Mechanism({name!r}, hc2), overwrite=True)\n")
    import sys
    sys.path.insert(0, str(tmp_path))
    try:
        assert main(["--import", f"rules_{command}"] + late + out) == 2
    finally:
        sys.path.remove(str(tmp_path))
    capsys.readouterr()
    assert name in mechanisms.names()
