import pytest

from cdmjax import perf


def test_cpu_model_names_the_cpu_and_its_vector_extension():
    """The throughput records say which CPU they were measured on (rates differ by CPU)."""
    cpu = perf.cpu_model()
    assert isinstance(cpu, str) and cpu
    if open("/proc/cpuinfo").read().count("model name"):  # Linux: "<model name> (<widest extension>)"
        assert cpu.endswith(")") and cpu.rsplit("(", 1)[1][:-1] in ("avx512f", "avx2", "avx", "sse4_2", "none")


@pytest.mark.slow  # three kernels of its own; the step's cost and linearity stay in the default run
def test_the_throughput_command_counts_robot_steps_and_rates_by_their_definitions(capsys):
    """A robot-step is one robot advanced by one 50 ms step: each row's count is its runs x
    robots x steps, its rate that count over the timed wall time, and the projection of the
    paper's evolution 10 runs x 600 generations x 50 genomes x 6 environments x 20 robots x
    4000 steps at the measured evolution rate."""
    import json

    from cdmjax.commands import throughput

    import time

    start = time.perf_counter()
    assert throughput.main(["--batches", "64", "--populations", "2", "--runs", "1", "--duration", "2",
                            "--numpy-duration", "0.5", "--repeats", "1", "--json"]) == 0
    elapsed = time.perf_counter() - start
    out = json.loads(capsys.readouterr().out)
    rows = {r["kernel"]: r for r in out["rows"]}
    steps = 2.0 / 0.05
    assert rows["benchmark"]["robot_steps"] == 64 * 20 * steps
    assert rows["evolution"]["batch"] == 2 * 1 * 6 and rows["evolution"]["robot_steps"] == 12 * 20 * steps
    assert rows["numpy"]["robot_steps"] == 20 * 0.5 / 0.05
    for r in out["rows"]:
        # a rate is its count over a wall time the command really spent: within the call's own
        # elapsed time, so no rate is above what the whole call allows
        assert 0 < r["wall_s"] <= elapsed
        assert r["robot_steps_per_s"] == pytest.approx(r["robot_steps"] / r["wall_s"])
        assert r["robot_steps_per_s"] >= r["robot_steps"] / elapsed
    assert out["robot_steps_per_s"] == rows["benchmark"]["robot_steps_per_s"] and out["best_batch"] == 64
    evo = out["projection"]
    assert evo["evolution_robot_steps"] == 10 * 600 * 50 * 6 * 20 * 4000
    assert evo["evolution_s"] == pytest.approx(evo["evolution_robot_steps"] / out["evolution_robot_steps_per_s"])


def test_the_gpu_checks_reference_is_of_todays_model():
    """A GPU session compares against this file: stale (another model), it would refuse."""
    import json

    from cdmjax.commands import gpu_check
    from cdmjax.config import get_preset, same_model

    ref = json.loads(gpu_check.REFERENCE.read_text())
    assert same_model(ref["model"], get_preset("paper"))
    assert len(ref["consensus_time"]) == len(ref["exit"]) == gpu_check.CHECK_SETTINGS
    assert len(ref["fitness"]) == gpu_check.CHECK_GENOMES


def test_the_gpu_checks_comparison_on_hand_made_results():
    import numpy as np

    from cdmjax.commands import gpu_check

    rng = np.random.default_rng(0)
    ref = dict(consensus_time=rng.uniform(50, 150, 1000).tolist(), exit=[1] * 900 + [0] * 100,
               fitness=rng.uniform(0, 1, 32).round(2).tolist())
    same = gpu_check.compare(ref, ref)
    assert same["passed"] and same["identical_run_share"] == 1.0 and same["fitness_identical_share"] == 1.0
    # other runs of the same distribution agree; a 10 s shift of T_N (about 10 standard errors) does not
    other = dict(ref, consensus_time=rng.uniform(50, 150, 1000).tolist())
    assert gpu_check.compare(other, ref)["passed"]
    shifted = dict(ref, consensus_time=(np.array(ref["consensus_time"]) + 10).tolist())
    res = gpu_check.compare(shifted, ref)
    assert not res["passed"] and res["failed"][0].startswith("mean T_N")
    # E_N 80 % against 90 % over 1000 runs each: 6.5 standard errors
    res = gpu_check.compare(dict(ref, exit=[1] * 800 + [0] * 200), ref)
    assert [f.split(" ")[0] for f in res["failed"]] == ["E_N"]
    # every fitness 0.1 higher: beyond the mean tolerance (0.05) and the mean absolute one (0.10, not above)
    res = gpu_check.compare(dict(ref, fitness=(np.array(ref["fitness"]) + 0.1).tolist()), ref)
    assert len(res["failed"]) == 1 and "on average" in res["failed"][0]


@pytest.mark.slow
def test_the_gpu_check_runs_its_main_path_on_the_cpu(tmp_path, capsys):
    """On the machine and JAX its reference was written with, the check's computations are
    the reference's bit for bit, and its timing rows count robot-steps by their definition."""
    import json

    from cdmjax.commands import gpu_check

    assert gpu_check.main(["--quick", "--batches", "64", "--other-policy-batches", "64", "--duration", "2",
                           "--repeats", "1", "--robots", "20", "--robots-batch", "8", "--budget-s", "900",
                           "--out", str(tmp_path / "g.json")]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out == json.loads((tmp_path / "g.json").read_text())
    assert out["comparison"]["passed"] and out["comparison"]["identical_run_share"] == 1.0
    assert [(r["kernel"], r["policy"]) for r in out["rows"]] == [("benchmark", "cpu"), ("evolution", "cpu"),
                                                                ("benchmark", "plain"), ("evolution", "plain"),
                                                                ("bench-N20-all_pairs", "cpu"), ("bench-N20-grid", "cpu")]
    assert [r["neighbour_overflows"] for r in out["rows"][-2:]] == [0, 0] and out["rows"][-1]["neighbours"] == "grid"
    for r in out["rows"]:
        assert r["robot_steps_per_s"] == pytest.approx(r["robot_steps"] / r["wall_s"])
    assert out["projection"]["evolution_robot_steps"] == 10 * 600 * 50 * 6 * 20 * 4000


def test_compare_speed_interleaves_the_checkouts_and_keeps_each_rows_best(monkeypatch, capsys, tmp_path):
    import json

    from cdmjax.commands import compare_speed

    calls, rates = [], {"base": iter([10.0, 30.0, 20.0]), "new": iter([15.0, 12.0, 40.0])}

    def fake(tree, args):
        name = "base" if tree == tmp_path.resolve() else "new"
        calls.append(name)
        row = dict(kernel="benchmark", mechanism="hc2", batch=64, robot_steps_per_s=next(rates[name]))
        return dict(cpu="test cpu", rows=[row])

    (tmp_path / "experiments").mkdir()
    (tmp_path / "experiments" / "throughput.py").write_text("")
    monkeypatch.setattr(compare_speed, "run_throughput", fake)
    assert compare_speed.main(["--baseline", str(tmp_path), "--rounds", "3", "--json", "--", "--batches", "64"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert calls == ["base", "new", "new", "base", "base", "new"]  # the order alternates round by round
    assert out["best"] == {"baseline": {"benchmark hc2 batch 64": 30.0}, "new": {"benchmark hc2 batch 64": 40.0}}
    assert out["ratio"] == {"benchmark hc2 batch 64": pytest.approx(40.0 / 30.0)} and out["args"] == ["--batches", "64"]
    assert compare_speed.main(["--baseline", str(tmp_path / "nowhere")]) == 2


@pytest.mark.slow
def test_compare_speed_runs_the_throughput_command_in_both_checkouts(capsys):
    """The real subprocess path, with this checkout as its own baseline."""
    import json
    from pathlib import Path

    from cdmjax.commands import compare_speed

    root = Path(__file__).resolve().parents[1]
    assert compare_speed.main(["--baseline", str(root), "--rounds", "1", "--json", "--", "--batches", "64",
                               "--populations", "", "--duration", "2", "--numpy-duration", "0", "--repeats", "1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out["ratio"]) == ["benchmark hc2 batch 64"] and out["ratio"]["benchmark hc2 batch 64"] > 0


def test_step_events_refuse_a_schedule_they_do_not_time():
    with pytest.raises(ValueError, match="schedule"):
        perf.step_events(20, 8, "grid", preset="argos")


@pytest.mark.slow  # kernels of its own; a measurement helper of `throughput`
def test_step_events_time_each_event_set_and_count_the_rebuilds():
    """Where a step's time goes (`throughput --step-events`): a time per event set, per
    robot-step by its definition; with cell lists also the rebuild and its share of polls."""
    out = perf.step_events(20, 8, "grid", steps=2, repeats=1)
    assert set(out["step_s"]) == set(perf.EVENT_STEPS) and out["neighbours"] == "grid"
    for k, v in out["step_s"].items():
        assert v > 0 and out["step_ns_per_robot"][k] == pytest.approx(v / (20 * 8) * 1e9)
    assert out["rebuild_s"] > 0 and 0 < out["rebuilt_share_of_polls"] <= 1  # robots move: some polls rebuild
    assert isinstance(out["lists_fresh"], bool)
    assert "rebuild_s" not in perf.step_events(20, 8, "all_pairs", steps=2, repeats=1)
