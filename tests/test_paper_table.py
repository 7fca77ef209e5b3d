"""The package's Table 1 and a cell's distance from it, on hand-worked cases."""

import math

import numpy as np
import pytest

from cdmjax.analysis import paper_table
from cdmjax.commands import fidelity


def test_the_packaged_table_has_every_cell_of_the_paper():
    t = paper_table.paper_table()
    assert len(t) == 5 * 2 * 4  # vm, mr, evo, hc1, hc2 x colours x difficulties
    assert t["vm", "Black", 0.67] == (192.5, pytest.approx(0.834)) and t["hc2", "White", 0.82] == (109.4, 0.75)


def test_a_cells_deviation_counts_both_samples():
    # 100 runs: 90 reach a consensus at 10 or 20 s (SD of those 90 below), 80 correct
    t = np.r_[np.full(45, 10.0), np.full(45, 20.0), np.full(10, np.nan)]
    e = np.r_[np.ones(80), np.zeros(20)]
    d = paper_table.cell_deviation(t, e, paper_t=14.0, paper_e=0.85, paper_settings=1000)
    sd = np.std(np.r_[np.full(45, 10.0), np.full(45, 20.0)], ddof=1)
    se_t = sd * math.sqrt(1 / 90 + 1 / (1000 * 0.9))
    assert d["z_T"] == pytest.approx((15.0 - 14.0) / se_t) and d["rel_T"] == pytest.approx(15 / 14 - 1)
    pooled = (100 * 0.8 + 1000 * 0.85) / 1100
    assert d["z_E"] == pytest.approx(-0.05 / math.sqrt(pooled * (1 - pooled) * (1 / 100 + 1 / 1000)))
    assert d["dE_points"] == pytest.approx(-5.0)
    # both at 100 %: no deviation, whatever the sizes; no spread: equal or infinitely far
    same = paper_table.cell_deviation(np.full(10, 5.0), np.ones(10), 5.0, 1.0)
    assert same["z_E"] == 0.0 and same["z_T"] == 0.0
    assert paper_table.cell_deviation(np.full(10, 5.0), np.ones(10), 4.0, 1.0)["z_T"] == math.inf
    assert paper_table.distance([dict(z_T=1.0, z_E=2.0), dict(z_T=-3.0, z_E=0.0)]) == 14.0


def test_the_variants_ranking_on_hand_made_rows():
    rows = [dict(variant="a", z_T=3.0, z_E=0.0, rel_T=0.10, dE_points=1.0),
            dict(variant="a", z_T=1.0, z_E=1.0, rel_T=-0.02, dE_points=-3.0),
            dict(variant="b", z_T=0.5, z_E=0.5, rel_T=0.01, dE_points=0.5),
            dict(variant="b", z_T=float("nan"), z_E=float("nan"), rel_T=float("nan"), dE_points=float("nan"))]
    r = fidelity.ranking(rows, ["a", "b"])
    assert [x["variant"] for x in r] == ["b", "a"]  # b: 0.5, a: 11
    assert r[1]["distance"] == 11.0 and r[1]["within_2se"] == 1 and r[0]["cells"] == 1
    assert r[1]["mean_abs_dT_percent"] == pytest.approx(6.0) and r[1]["mean_abs_dE_points"] == pytest.approx(2.0)
