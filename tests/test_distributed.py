"""Two JAX processes (jax.distributed over gloo, one CPU device each) give the results of one."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cdmjax import io

BENCH = ["benchmark", "--mechanisms", "vm", "--difficulties", "0.52", "--settings", "6", "--duration", "60"]
EVOLVE = ["evolve", "--runs", "2", "--generations", "2", "--population", "6", "--duration", "20"]


def _run(cmd, env=None):
    r = subprocess.run([sys.executable, "-m", *cmd], capture_output=True, text=True, timeout=600,
                       env=dict(os.environ, **(env or {})))
    assert r.returncode == 0, r.stderr[-3000:]
    return r


def _single(cmd, out):  # one process, one device
    return _run(["experiments." + cmd[0], *cmd[1:], "--out", str(out)], env=dict(CDMJAX_HOST_DEVICES="1"))


def _two(cmd, out, logs):
    return _run(["experiments.launch", "--processes", "2", "--logs", str(logs), *cmd, "--out", str(out)])


@pytest.mark.slow
def test_two_processes_run_a_benchmark_bit_for_bit(tmp_path):
    r = _two(BENCH, tmp_path / "b2", tmp_path / "logs_b")
    assert "process 0 of 2: 1 local device(s), 2 in all" in r.stderr  # the batch did span both processes
    _single(BENCH, tmp_path / "b1")
    cells = sorted(p.name for p in (tmp_path / "b1" / "raw").rglob("*.npz"))
    assert len(cells) == 2 and cells == sorted(p.name for p in (tmp_path / "b2" / "raw").rglob("*.npz"))
    for name in cells:
        one = np.load(next((tmp_path / "b1" / "raw").rglob(name)))
        two = np.load(next((tmp_path / "b2" / "raw").rglob(name)))
        for f in one.files:
            np.testing.assert_array_equal(one[f], two[f], err_msg=f"{name}: {f}")
    assert io.read_csv(tmp_path / "b1" / "summary.csv") == io.read_csv(tmp_path / "b2" / "summary.csv")
    # the second process ran (its log exists) but wrote no results of its own
    assert (tmp_path / "logs_b" / "process1.log").exists()


@pytest.mark.slow
def test_two_processes_run_an_evolution_bit_for_bit(tmp_path):
    _two(EVOLVE, tmp_path / "e2", tmp_path / "logs_e")
    _single(EVOLVE, tmp_path / "e1")
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]
    assert strip(io.read_csv(tmp_path / "e1" / "log.csv")) == strip(io.read_csv(tmp_path / "e2" / "log.csv"))
    best = [json.loads((tmp_path / e / "best_individuals.json").read_text())["individuals"] for e in ("e1", "e2")]
    assert best[0] == best[1]


def test_launch_refuses_an_unknown_command(capsys):
    from cdmjax.commands import launch
    assert launch.main(["--processes", "2", "nonsense"]) == 2
    assert "unknown command" in capsys.readouterr().err


def test_bad_distributed_environment_is_a_clear_error():
    r = subprocess.run([sys.executable, "-m", "experiments.benchmark", "--help"], capture_output=True, text=True,
                       env=dict(os.environ, CDMJAX_NUM_PROCESSES="2", CDMJAX_PROCESS_ID="5",
                                CDMJAX_COORDINATOR="localhost:1"), timeout=120)
    assert r.returncode == 2 and r.stderr.strip().startswith("error: CDMJAX_PROCESS_ID")


SLURM_STEP = dict(SLURM_JOB_ID="4242", SLURM_STEP_NODELIST="node[001-002]", SLURM_NTASKS="2", SLURM_PROCID="1",
                  SLURM_LOCALID="0")


def test_a_slurm_step_is_joined_by_jaxs_own_detection(monkeypatch):
    """Without the CDMJAX_* variables, the variables a SLURM step of two tasks sets make a
    command join through jax.distributed.initialize() with no arguments (JAX reads them);
    the call is recorded, not made. With CDMJAX_NUM_PROCESSES set, that wins."""
    from cdmjax.swarm import devices

    calls = []
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # the join rewrites it: restored after
    monkeypatch.setattr(devices.jax.distributed, "initialize", lambda *a, **k: calls.append((a, k)))
    monkeypatch.setattr(devices.jax.config, "update", lambda *a: None)
    for k in (*devices.DISTRIBUTED_ENV, "OMPI_MCA_orte_hnp_uri", "OMPI_COMM_WORLD_SIZE", "SLURM_STEP_NUM_TASKS"):
        monkeypatch.delenv(k, raising=False)
    for k, v in SLURM_STEP.items():
        monkeypatch.setenv(k, v)
    assert devices.scheduler_processes() == ("slurm", 2)
    assert devices.init_distributed_from_env() and calls == [((), {})]
    # JAX's own detection reads the same step: process 1 of 2, coordinator on the first node
    from jax._src.clusters.slurm_cluster import SlurmCluster
    assert SlurmCluster.is_env_present() and SlurmCluster.get_process_count() == 2
    assert SlurmCluster.get_process_id() == 1 and SlurmCluster.get_coordinator_address(None, None).startswith("node001:")
    # a batch script of a two-task job run without srun: a step of one task, no join
    monkeypatch.setenv("SLURM_STEP_NUM_TASKS", "1")
    assert devices.scheduler_processes() is None
    monkeypatch.delenv("SLURM_STEP_NUM_TASKS")
    # one task: no join; the project's own variables take precedence over the scheduler's
    monkeypatch.setenv("SLURM_NTASKS", "1")
    assert devices.scheduler_processes() is None and not devices.init_distributed_from_env()
    monkeypatch.setenv("SLURM_NTASKS", "2")
    monkeypatch.setenv("CDMJAX_NUM_PROCESSES", "1")
    assert not devices.init_distributed_from_env() and len(calls) == 1
    monkeypatch.delenv("CDMJAX_NUM_PROCESSES")
    monkeypatch.setenv("SLURM_NTASKS", "two")
    with pytest.raises(ValueError, match="not an integer"):
        devices.scheduler_processes()
