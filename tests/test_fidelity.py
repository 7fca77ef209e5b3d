import pytest

from cdmjax import io
from cdmjax.config import SimConfig, steps_of
from cdmjax.commands import fidelity

pytestmark = pytest.mark.plain_backend  # what these tests check does not depend on the forms (conftest.py)

SMALL = ["--models", "dt=0.1", "--difficulties", "0.25,0.82", "--settings", "3",
         "--duration", "30"]


def test_periods_are_whole_numbers_of_steps():
    assert SimConfig().every(0.15) == 3 and SimConfig().every(1.0) == 20  # 2.9999... and 20.000...
    assert steps_of(0.3, 0.1) == 3  # 2.9999999999999996
    with pytest.raises(ValueError, match="not a whole number of steps"):
        SimConfig(dt=0.1).validate()  # proximity 0.15 s = 1.5 steps: no silent rounding
    assert SimConfig(dt=0.1, proximity_period=0.1).periods() == {
        "proximity_period": (0.1, 1), "ground_period": (0.2, 2), "broadcast_period": (1.0, 10)}


@pytest.mark.heavy
def test_fidelity_rows_periods_and_a_cache_keyed_on_the_protocol(tmp_path):
    out = tmp_path / "f"
    assert fidelity.main(SMALL + ["--out", str(out)]) == 0
    rows = io.read_csv(out / "fidelity.csv")
    assert len(rows) == 1 * 2 * 4 * 2  # variants x difficulties x mechanisms x colours
    dt01 = [r for r in rows if r["variant"] == "dt=0.1"][0]
    assert dt01["periods"].startswith("proximity 0.1 s = 1 steps") and dt01["dt"] == "0.1"
    # every cell has the paper's value (its whole Table 1) and its distance in standard errors
    vm = next(r for r in rows if (r["rho"], r["mechanism"], r["dominant"]) == ("0.82", "vm", "White"))
    assert float(vm["paper_T"]) == 206.3 and float(vm["paper_E"]) == pytest.approx(0.602)
    assert all(r["z_T"] not in ("", "nan") and r["z_E"] not in ("", "nan") for r in rows)
    md = (out / "fidelity.md").read_text()
    assert md.startswith("Distance from the paper's Table 1") and "| dt=0.1 | 16 |" in md
    # another seed in the same folder computes its own cells instead of reusing these
    assert fidelity.main(SMALL + ["--seed", "1", "--out", str(out)]) == 0
    again = io.read_csv(out / "fidelity.csv")
    assert [r["mean_consensus_time"] for r in again] != [r["mean_consensus_time"] for r in rows]
    assert fidelity.main(SMALL + ["--out", str(out)]) == 0
    assert io.read_csv(out / "fidelity.csv") == rows  # and the first protocol's cells are still there
    assert fidelity.main(["--models", "base,warp-drive", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
