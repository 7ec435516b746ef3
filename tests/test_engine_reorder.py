"""Rows between the user's order and the engine's (adem.engine.cpu.reorder) against NumPy's
fancy indexing, and a Simulation that takes up what the user changed between runs."""
from __future__ import annotations

import numpy as np
import pytest

import adem
from adem.engine.cpu import reorder
from helpers import DT, impact_setup


@pytest.mark.parametrize("shape, dtype", [((50, 3), np.float64), ((50, 2), np.int64), ((50,), np.float64),
                                          ((50,), np.bool_)])
def test_scatter_rows_and_rows_match_agree_with_fancy_indexing(shape, dtype):
    rng = np.random.default_rng(1)
    order = rng.permutation(shape[0])
    mine = (rng.random(shape) * 10).astype(dtype)
    user = np.zeros(shape, dtype)
    reorder.scatter_rows(user, order, mine)
    expected = np.zeros(shape, dtype)
    expected[order] = mine
    assert np.array_equal(user, expected)
    assert reorder.rows_match(user, order, mine)
    changed = user.copy()
    changed.reshape(-1)[37] = not changed.reshape(-1)[37] if dtype == np.bool_ else changed.reshape(-1)[37] + 1
    assert not reorder.rows_match(changed, order, mine)
    assert not reorder.rows_match(user[:-1], order[:-1], mine)  # another shape
    assert not reorder.rows_match(user.astype(np.float32), order, mine)  # another dtype


def test_rows_with_nan_never_match_as_in_array_equal():
    order = np.arange(4)
    a = np.array([1.0, np.nan, 2.0, 3.0])
    assert not reorder.rows_match(a, order, a.copy())
    assert not np.array_equal(a, a)


def test_a_velocity_changed_between_runs_is_taken_up():
    sim = adem.Simulation(impact_setup(25, np.random.default_rng(8), 0.7), dt=DT, threads=2)
    sim.run(10)
    assert not sim.engine._g.differs(sim.state, sim.external_force)
    v = sim.state.velocities[3].copy()
    sim.state.velocities[3] += (0.0, 0.0, 5.0)
    assert sim.engine._g.differs(sim.state, sim.external_force)
    sim.run(1)
    assert sim.state.velocities[3, 2] > v[2] + 4.0
    assert not sim.engine._g.differs(sim.state, sim.external_force)
