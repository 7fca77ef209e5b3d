"""Generalisation sweeps: the grid, the arena scaling, one call per shape, the command."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from cdmjax import benchmark, io, mechanisms, sweep
from cdmjax.config import get_preset, override
from cdmjax.evolution.individuals import save_individuals
from cdmjax.mechanisms import N_GENES
from cdmjax.swarm import simulator
from cdmjax.commands import sweep as sweep_cli

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

PAPER = get_preset("paper")


def test_one_axis_at_a_time_grid_and_the_full_factorial():
    points = sweep.grid_points(PAPER, sweep.DEFAULT_GRID)
    assert points[0] == sweep.Point(sweep.CENTRE, 0.7, 20, 4, 0.0)
    assert len(points) == 13 and len({p.values() for p in points}) == 13  # 4 axes x 4 values, centre once
    for p in points[1:]:  # each point differs from the centre in its own axis only
        diff = [a for a in sweep.AXES if getattr(p, a) != getattr(points[0], a)]
        assert diff == [p.varied]
    assert len(sweep.grid_points(PAPER, sweep.DEFAULT_GRID, full=True)) == 4 ** 4


def test_arena_grows_at_the_tile_size_to_keep_the_density():
    for n, g in ((10, 14), (20, 20), (50, 32), (100, 45)):
        p = sweep.point_preset(PAPER, sweep.Point("n_robots", 0.7, n, 4, 0.0))
        assert p.config.grid_tiles == g and np.isclose(p.params.arena_size, 0.1 * g)
        assert abs(n / p.params.arena_size ** 2 - 5.0) < 0.2  # 20 robots in 4 m^2
        fixed = sweep.point_preset(PAPER, sweep.Point("n_robots", 0.7, n, 4, 0.0), fixed_arena=True)
        assert fixed.config.grid_tiles == 20 and fixed.params.arena_size == 2.0 and fixed.config.n_robots == n


def test_points_of_one_shape_share_a_kernel_call():
    groups = sweep.groups(PAPER, sweep.grid_points(PAPER, sweep.DEFAULT_GRID))
    assert len(groups) == 7  # N 10/50/100 and Q 1/2/8 apart; the rest with the centre
    centre_group = groups[(20, 4, 20)]
    assert {p.varied for p in centre_group} == {sweep.CENTRE, "comm_range", "cluster_scale"}
    assert len(centre_group) == 7


@pytest.mark.parametrize("spec,match", [(["n_robots=10,11"], "even"), (["speed=1"], "axis"),
                                        (["comm_range=0"], "positive"), (["queue_size=x"], "ints"),
                                        (["cluster_scale=-1"], ">= 0")])
def test_bad_grids_are_refused(spec, match):
    with pytest.raises(ValueError, match=match):
        sweep.parse_grid(spec)


def test_a_group_call_equals_each_point_run_alone():
    """Per-run communication ranges and clustered floors in one call give every cell the
    runs it gets alone (the benchmark's cell for a uniform floor)."""
    protocol = benchmark.Protocol(settings=3, duration=60.0)
    pts = [sweep.Point("comm_range", 0.25, 20, 4, 0.0), sweep.Point("comm_range", 0.5, 20, 4, 0.0),
           sweep.Point("cluster_scale", 0.5, 20, 4, 2.0)]
    entry = sweep.entries(["hc2"])[0]
    batch = sweep.group_batch(protocol, PAPER, pts, 0.52)
    cells = sweep.run_group(entry, protocol, PAPER, pts, 0.52, batch)
    for p in pts:
        alone = dataclasses.replace(protocol, preset=override(PAPER, comm_range=p.comm_range))
        for dom in ("White", "Black"):
            if p.cluster_scale == 0:  # exactly representable ranges: the benchmark's cell bit for bit
                want = benchmark.run_cell(mechanisms.get("hc2"), 0.52, dom, alone)
            else:
                s, k = benchmark.cell_settings(alone, 0.52, dom, p.cluster_scale)
                want = jax.tree_util.tree_map(np.asarray, simulator.simulate(
                    mechanisms.get("hc2"), s, k, alone.config, alone.params, 60.0, early_stop=True))
                want = {f.name: getattr(want, f.name) for f in dataclasses.fields(want)}
            for f in ("consensus_time", "exit", "correct_time"):
                np.testing.assert_array_equal(cells[p, dom][f], want[f], err_msg=f"{p.tag} {dom} {f}")
    assert not np.array_equal(cells[pts[0], "White"]["consensus_time"], cells[pts[1], "White"]["consensus_time"],
                              equal_nan=True)


# The default run sweeps two axes that share the centre's kernel shape (one compiled kernel
# per mechanism); -m slow sweeps all four, with a swarm size and a queue size of their own.
# (An axis left out of --grid takes its default values: the small case names the centre's.)
SMALL = dict(mechanisms="vm", grid=["comm_range=0.3", "n_robots=20", "queue_size=4", "cluster_scale=1"],
             axes=["comm_range", "cluster_scale"], shapes=1)
FULL = dict(mechanisms="vm,hc2", grid=["comm_range=0.3", "n_robots=10", "queue_size=2", "cluster_scale=1"],
            axes=["comm_range", "n_robots", "queue_size", "cluster_scale"], shapes=3)


@pytest.mark.parametrize("case", [SMALL, pytest.param(FULL, marks=pytest.mark.slow)], ids=["two_axes", "four_axes"])
def test_sweep_command_end_to_end_with_networks_and_cache(tmp_path, capsys, case):
    rng = np.random.default_rng(0)
    save_individuals(tmp_path / "best.json", [dict(run=r, fitness=1.0, genome=rng.uniform(-1, 1, N_GENES))
                                              for r in (3, 7)])
    out = tmp_path / "sw"
    argv = ["--settings", "2", "--duration", "20", "--mechanisms", case["mechanisms"], "--evolved",
            str(tmp_path / "best.json"), *[x for g in case["grid"] for x in ("--grid", g)], "--out", str(out)]
    assert sweep_cli.main(argv) == 0
    rows = io.read_csv(out / "sweep.csv")
    axes = case["axes"]
    mechs = case["mechanisms"].split(",") + ["evo3", "evo7"]
    assert len(rows) == (1 + len(axes)) * len(mechs) * 2  # centre + one point per axis, 2 colours
    assert {r["mechanism"] for r in rows} == set(mechs)
    assert {r["varied"] for r in rows} == {"centre", *axes}
    small = [r for r in rows if r["n_robots"] == "10"]
    assert {r["grid_tiles"] for r in small} == ({"14"} if "n_robots" in axes else set())
    clustered = [float(r["same_colour_neighbours"]) for r in rows if r["cluster_scale"] == "1"]
    uniform = [float(r["same_colour_neighbours"]) for r in rows if r["varied"] == "centre"]
    assert min(clustered) > max(uniform)
    names = list(dict.fromkeys(r["mechanism"] for r in rows))
    for m, key, scale in (("E", "exit_probability", 100.0), ("T", "mean_consensus_time", 1.0)):
        assert (out / f"heatmap_{m}_rho0.52.png").stat().st_size > 0
        panels = [p for p in json.loads((out / f"heatmap_{m}_rho0.52.json").read_text()) if p["images"]]
        assert len(panels) == 2 * 4  # dominant colour x axis (an axis at the centre alone: one column)
        for i, dom in enumerate(("White", "Black")):
            centre = {r["mechanism"]: r for r in rows if r["varied"] == "centre" and r["dominant"] == dom}
            for j, axis in enumerate(("comm_range", "n_robots", "queue_size", "cluster_scale")):
                panel = panels[4 * i + j]
                col = panel["xticks"].index(f"{float(centre[names[0]][axis]):g}")
                drawn = [row[col] for row in panel["images"][0]]
                expected = [scale * float(centre[n][key]) for n in names]
                assert drawn == [None if np.isnan(v) else pytest.approx(v) for v in expected], (m, dom, axis)
        assert m == "T" or any(v is not None for p in panels for row in p["images"][0] for v in row)
    setup = json.loads((out / "setup.json").read_text())
    assert setup["points"] == 1 + len(axes) and setup["kernel_shapes"] == case["shapes"]
    capsys.readouterr()
    assert sweep_cli.main(argv) == 0  # everything cached: no kernel call
    assert "runs [" not in capsys.readouterr().err
    assert io.read_csv(out / "sweep.csv") == rows


@pytest.mark.parametrize("extra,match", [(["--grid", "n_robots=7"], "even"), (["--evolved", "missing.json"], "no evolved"),
                                         (["--mechanisms", "ann"], "genome"), (["--difficulties", "1.5"], "rho")])
def test_sweep_command_refuses_bad_input_before_compute(tmp_path, capsys, extra, match):
    assert sweep_cli.main(["--evolved", "none", "--out", str(tmp_path / "o")] + extra) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not (tmp_path / "o").exists()
