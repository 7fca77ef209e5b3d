"""Sharding the batch over 1 or 3 (simulated) devices, 2 and 8 with -m slow, gives identical results."""

import functools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPT = """
import json, sys
import jax, numpy as np
from cdmjax import benchmark, mechanisms
from cdmjax.evolution.loop import Evolution, EvolutionSetup
from cdmjax.swarm.devices import Execution
ex = Execution.from_env()
r = benchmark.run_cell(mechanisms.get("hc1"), 0.52, "White", benchmark.Protocol(settings=11, duration=80.0),
                       batch_size=6, execution=ex)
fit = []
if sys.argv[1] == "evolution":  # the first generation's fitness: the evaluation is what is spread over devices
    evo = Evolution(EvolutionSetup(runs=1, population=4, generations=2, patterns=1, duration=10.0), execution=ex)
    fit = np.asarray(evo.init().fitness).tolist()
print(json.dumps(dict(devices=jax.device_count(), block=ex.resolved().block_size, t=np.nan_to_num(r["consensus_time"], nan=-1).tolist(),
                      f=r["final_correct_fraction"].tolist(), fit=fit)))
"""


@functools.lru_cache(maxsize=None)
def run_with(n, block=None, evolution=True):
    """One process with n devices: a benchmark cell and (evolution) an evolution's first fitness."""
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n}", JAX_PLATFORMS="cpu",
               PYTHONPATH=str(Path(__file__).parent.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    if block is not None:
        env["CDMJAX_BLOCK"] = str(block)
    out = subprocess.run([sys.executable, "-c", SCRIPT, "evolution" if evolution else "cell"], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _same(a, b):
    return a["t"] == b["t"] and a["f"] == b["f"] and a["fit"] == b["fit"]


@pytest.mark.heavy
def test_a_benchmark_cell_does_not_depend_on_the_device_count_and_block_size_together():
    """One process per case (a device count is fixed at start): 1 device in one block
    against 3 devices in blocks of 1 run (batches of 6 and 5 runs: the 5 padded). An
    evolution's fitness and the two factors apart with -m slow; blocks alone on one
    device in test_simulator.py."""
    one, blocked = run_with(1, evolution=False), run_with(3, block=1, evolution=False)
    assert (one["devices"], blocked["devices"]) == (1, 3) and one["fit"] == blocked["fit"] == []
    assert (one["block"], blocked["block"]) == (256, 1)
    assert _same(blocked, one)


@pytest.mark.slow
def test_results_do_not_depend_on_the_device_count_or_the_block_size():
    one, three, blocked = run_with(1), run_with(3), run_with(3, block=1)  # with an evolution's fitness
    assert three["devices"] == 3 and three["block"] == 256 and np.size(one["fit"]) == 4
    assert _same(three, one) and _same(blocked, three)


@pytest.mark.slow
def test_results_on_two_and_eight_devices():
    one, two, eight = run_with(1), run_with(2), run_with(8)
    assert (two["devices"], eight["devices"]) == (2, 8)
    assert _same(two, one) and _same(eight, one)


def test_padding_repeats_the_last_run():
    """simulate pads a batch to its devices and blocks this way (the subprocess tests above
    run 6- and 5-run batches on 3 devices, and blocks of 1 run)."""
    from cdmjax.swarm import devices
    import jax.numpy as jnp

    y = np.asarray(devices.pad_to(jnp.arange(5), 5, 8))
    assert y.tolist() == [0, 1, 2, 3, 4, 4, 4, 4]
    assert devices.pad_to(jnp.arange(4), 4, 4).tolist() == [0, 1, 2, 3]


def test_gpu_check_comparison():
    from cdmjax.commands.gpu_check import compare

    rng = np.random.default_rng(0)
    t = rng.normal(60.0, 15.0, 1024)
    t[:50] = -1.0  # no consensus
    ref = dict(consensus_time=t.tolist(), exit=(rng.random(1024) < 0.9).astype(int).tolist(),
               fitness=rng.choice([0.8, 0.9, 1.0], 32).tolist())
    same = compare(ref, ref)
    assert same["passed"] and same["identical_run_share"] == 1.0 and same["failed"] == []
    # other arithmetic: every run different, same distribution -> passes
    t2 = rng.normal(60.0, 15.0, 1024)
    t2[:50] = -1.0
    other = compare(dict(ref, consensus_time=t2.tolist()), ref)
    assert other["passed"] and other["identical_run_share"] < 0.06, other  # only the 50 non-consensus runs agree
    # 3 s slower on average (about 4.5 standard errors): fails and says so
    slow = compare(dict(ref, consensus_time=[x + 3.0 if x >= 0 else x for x in t]), ref)
    assert not slow["passed"] and slow["failed"][0].startswith("mean T_N")
    # 10 points fewer exits, and fitness off by 0.15 for every genome
    worse = compare(dict(ref, exit=[0] * 103 + ref["exit"][103:], fitness=[f - 0.15 for f in ref["fitness"]]), ref)
    assert not worse["passed"] and any(r.startswith("E_N") for r in worse["failed"])
    assert any(r.startswith("fitness differs") for r in worse["failed"])
    assert any("mean absolute difference" in r for r in worse["failed"])


def test_the_commands_split_the_cpu_before_jax_starts():
    """Importing `cdmjax.commands` (every command does first) gives one device per core."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(CDMJAX_HOST_DEVICES="3", JAX_PLATFORMS="cpu",
               PYTHONPATH=str(Path(__file__).parent.parent) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    code = "import cdmjax.commands, jax; print(jax.device_count())"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "3"


def test_gpu_check_refuses_a_reference_of_another_model(tmp_path, monkeypatch, capsys):
    from cdmjax.commands import gpu_check

    ref = tmp_path / "ref.json"
    ref.write_text(json.dumps(dict(consensus_time=[1.0], exit=[1], fitness=[1.0])))  # no model: the old one
    monkeypatch.setattr(gpu_check, "REFERENCE", ref)
    assert gpu_check.main([]) == 2
    assert "another model" in capsys.readouterr().err
    # --reference names the file (an installed package has no checkout beside it)
    assert gpu_check.main(["--reference", str(ref)]) == 2 and "another model" in capsys.readouterr().err
    assert gpu_check.main(["--reference", str(tmp_path / "none.json")]) == 2
    assert "no reference at" in capsys.readouterr().err


def test_split_devices_wait_for_each_other_at_collectives():
    # XLA's CPU runtime aborts a process whose devices arrive at a collective more than
    # 40 s apart by default; the split host raises that, and JAX starts with the flags
    code = ("from cdmjax.swarm.devices import use_host_cores; use_host_cores(2); import os, jax; "
            "print(len(jax.devices())); print(os.environ['XLA_FLAGS'])")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "CDMJAX_HOST_DEVICES")}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    n, flags = out.strip().splitlines()
    assert n == "2" and "--xla_cpu_collective_call_terminate_timeout_seconds=86400" in flags
