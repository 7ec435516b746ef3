"""The peers' shipped inputs do the same work per step as ours (benchmarks/README.md)."""
import sys
from pathlib import Path

import pytest

import adem

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))
import bench_throughput as bt  # noqa: E402


def test_shipped_liggghts_input_holds_the_bonds():
    k = bt.check_liggghts_cohesion(BENCH / "peers", adem.Material.silica())
    m = adem.Material.silica()
    assert k == pytest.approx(m.pull_off_force / (3.141592653589793 * m.radius * m.equilibrium_overlap), rel=1e-3)


def test_an_input_that_lets_the_bonds_go_is_refused(tmp_path):
    text = (BENCH / "peers" / "liggghts.in").read_text().replace("2.0924e8", "1e5")
    (tmp_path / "liggghts.in").write_text(text)
    with pytest.raises(RuntimeError, match="does not hold the bonds"):
        bt.check_liggghts_cohesion(tmp_path, adem.Material.silica())
