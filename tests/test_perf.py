import pytest

from cdmjax import perf


def test_cpu_model_names_the_cpu_and_its_vector_extension():
    """The throughput records say which CPU they were measured on (rates differ by CPU)."""
    cpu = perf.cpu_model()
    assert isinstance(cpu, str) and cpu
    if open("/proc/cpuinfo").read().count("model name"):  # Linux: "<model name> (<widest extension>)"
        assert cpu.endswith(")") and cpu.rsplit("(", 1)[1][:-1] in ("avx512f", "avx2", "avx", "sse4_2", "none")


def test_the_throughput_command_counts_robot_steps_and_rates_by_their_definitions(capsys):
    """A robot-step is one robot advanced by one 50 ms step: each row's count is its runs x
    robots x steps, its rate that count over the timed wall time, and the projection of the
    paper's evolution 10 runs x 600 generations x 50 genomes x 6 environments x 20 robots x
    4000 steps at the measured evolution rate."""
    import json

    from cdmjax.commands import throughput

    assert throughput.main(["--batches", "64", "--populations", "2", "--runs", "1", "--duration", "2",
                            "--numpy-duration", "0.5", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    rows = {r["kernel"]: r for r in out["rows"]}
    steps = 2.0 / 0.05
    assert rows["benchmark"]["robot_steps"] == 64 * 20 * steps
    assert rows["evolution"]["batch"] == 2 * 1 * 6 and rows["evolution"]["robot_steps"] == 12 * 20 * steps
    assert rows["numpy"]["robot_steps"] == 20 * 0.5 / 0.05
    for r in out["rows"]:
        assert r["robot_steps_per_s"] == pytest.approx(r["robot_steps"] / r["wall_s"])
    assert out["robot_steps_per_s"] == rows["benchmark"]["robot_steps_per_s"] and out["best_batch"] == 64
    evo = out["projection"]
    assert evo["evolution_robot_steps"] == 10 * 600 * 50 * 6 * 20 * 4000
    assert evo["evolution_s"] == pytest.approx(evo["evolution_robot_steps"] / out["evolution_robot_steps_per_s"])
