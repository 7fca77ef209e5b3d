"""The replay: the benchmark's run, as a self-contained page that renders in a browser."""

import re
import subprocess

import numpy as np
import pytest

from cdmjax import benchmark, mechanisms
from cdmjax.commands import replay

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

ARGS = ["--mechanism", "hc2", "--difficulty", "0.52", "--dominant", "Black", "--seed", "3", "--setting", "2",
        "--duration", "120", "--stride", "20"]


def test_the_replayed_run_is_the_benchmarks_run():
    protocol = benchmark.Protocol(settings=4, duration=120.0, seed=3)
    cell = benchmark.run_cell(mechanisms.get("hc2"), 0.52, "Black", protocol)
    data = replay.replay_data(mechanisms.get("hc2"), 0.52, "Black", protocol, 2, stride=20)
    want = float(cell["consensus_time"][2])
    got = data["consensus_time"]
    assert (np.isnan(want) and got is None) or abs(got - round(want, 2)) < 1e-9
    assert bool(cell["exit"][2]) == data["exit"]
    assert len(data["time"]) == 120 and len(data["x"][0]) == 20  # 2400 steps / 20, 20 robots
    # the last frame (t = 120 s) against the kernel's own final state of that run, simulated
    # without early stop: Black dominates, so the White share is 1 - the fraction correct
    import jax
    from cdmjax.swarm.simulator import simulate
    settings, keys = benchmark.cell_settings(protocol, 0.52, "Black")
    one = jax.tree_util.tree_map(lambda x: x[2:3], settings)
    final = simulate(mechanisms.get("hc2"), one, keys[2:3], protocol.config, protocol.params, 120.0)
    assert data["time"][-1] == 120.0
    assert data["white_share"][-1] == pytest.approx(1.0 - float(final.final_correct_fraction[0]))


def test_the_page_renders_every_frame_in_a_headless_browser(tmp_path, chromium):
    out = tmp_path / "run.html"
    assert replay.main(ARGS + ["--out", str(out)]) == 0
    page = out.read_text()
    assert "http://" not in page and "https://" not in page  # nothing to fetch: viewable offline
    cmd = [*chromium, f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=15000", "--dump-dom",
           out.as_uri() + "#selftest"]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    m = re.search(r'data-selftest="frames=(\d+) rendered=(\d+) robots=(\d+) light_pixels=(\d+)"', dom)
    assert m, dom[-2000:]
    frames, rendered, robots, lit = map(int, m.groups())
    assert frames == 120 and rendered >= frames and robots == 20 and lit > 1000


def test_bad_replay_input_is_a_one_line_error(tmp_path, capsys):
    assert replay.main(["--mechanism", "nope", "--out", str(tmp_path / "a.html")]) == 2
    assert "unknown mechanism" in capsys.readouterr().err
    assert replay.main(["--difficulty", "1.5", "--out", str(tmp_path / "a.html")]) == 2
    assert "(0, 1]" in capsys.readouterr().err
    assert replay.main(["--mechanism", "ann", "--out", str(tmp_path / "a.html")]) == 2
    assert "genome" in capsys.readouterr().err
    assert not (tmp_path / "a.html").exists()
