"""The JKR + Wada law on the CUDA backend (Numba's CUDA simulator: tiny bodies, few steps):
the law seen from a pair's other grain is its exact mirror (the CUDA engine evaluates every
pair from both sides), the head-on sticking threshold and rebound speed against the closed
form, each spring below and above its critical displacement, the energy budget, CUDA
against CPU to 1e-12 for a spinning aggregate collision through rebuilds (history carried
across the device's reordering), a checkpoint moved CPU -> CUDA -> CPU, and an ensemble of
two JKR bodies that runs each as alone."""
import numpy as np
import pytest

import adem
from helpers import N_HAT, R, SILICA, T_HAT, tree_aggregate
from test_engine_jkr_wada import DT_JKR, JKR, V_C, _head_on, _sheared_pair, jkr_simulation, sheared_pair

pytest.importorskip("numba_cuda")
from test_engine_cuda import assert_same_run  # noqa: E402

from adem.model import jkr_wada  # noqa: E402
from adem.model.layout import MEMORY, N_MEMORY  # noqa: E402

# the outputs of the law seen from j, against those seen from i: (field from i, sign, field from j)
_MIRRORED = ([(f"force_{c}", -1.0, f"force_{c}") for c in "xyz"]
             + [(f"torque_i_{c}", 1.0, f"torque_j_{c}") for c in "xyz"]
             + [(f"torque_j_{c}", 1.0, f"torque_i_{c}") for c in "xyz"]
             + [(name, 1.0, name) for name in ("elastic", "adhesive", "power_normal", "power_sliding",
                                               "power_rolling", "power_twisting", "overlap", "damping", "in_contact")]
             + [(name, -1.0 if jkr_wada.HISTORY._fields.index(name) in jkr_wada.ANTISYMMETRIC else 1.0, name)
                for name in jkr_wada.HISTORY._fields])


def test_the_law_seen_from_the_other_grain_is_its_exact_mirror():
    # random pairs, stretched and compressed, forming, held and breaking, springs loaded
    # and yielding: from j's side (x_i − x_j, i and j swapped, the history's ANTISYMMETRIC
    # fields negated) the forces are negated, the torques swapped and the rest the same, bitwise
    law = adem.Contact("jkr", "wada", wada=adem.model.material.WadaParameters(viscoelastic_time=1e-11))
    p = law.parameters(SILICA, 1.0, 0.0, 1.3 * R)
    rng = np.random.default_rng(7)
    reach = jkr_wada.reach(p)
    assert jkr_wada.ANTISYMMETRIC == (jkr_wada.HISTORY.slide_x, jkr_wada.HISTORY.slide_y, jkr_wada.HISTORY.slide_z)
    for _ in range(1500):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        ri, rj = R * (1.0 + 0.3 * rng.random(2))
        d = (ri + rj - rng.uniform(-1.2 * reach, 3.0 * reach)) * n
        vi, vj, wi, wj = rng.normal(size=3), rng.normal(size=3), 1e6 * rng.normal(size=3), 1e6 * rng.normal(size=3)
        h = np.r_[float(rng.random() < 0.7), 1e-9 * rng.normal(size=6), 0.05 * rng.normal()]
        h_j = h.copy()
        h_j[list(jkr_wada.ANTISYMMETRIC)] *= -1.0
        memory = np.zeros(N_MEMORY)
        memory[MEMORY.damping], memory[MEMORY.in_contact] = 1e-7 * rng.normal(), h[0]
        from_i = jkr_wada.pair_interaction(*d, ri, rj, *vi, *vj, *wi, *wj, p, memory, jkr_wada.History(*h), 0.0, 0.0,
                                           DT_JKR)._asdict()
        from_j = jkr_wada.pair_interaction(*-d, rj, ri, *vj, *vi, *wj, *wi, p, memory, jkr_wada.History(*h_j), 0.0,
                                           0.0, DT_JKR)._asdict()
        for a, sign, b in _MIRRORED:
            assert from_i[a] == sign * from_j[b], (a, from_i[a], from_j[b])


@pytest.mark.parametrize("ratio", [0.95, 1.1])
def test_head_on_threshold_and_rebound_speed_on_cuda_as_on_the_cpu(ratio):
    # 250 steps of 1/240 of the normal period cover the whole contact (touching after 5.5)
    v_rel, gpu = _head_on(ratio * V_C, steps=250, backend="cuda", approach_steps=5.5)
    _, cpu = _head_on(ratio * V_C, steps=250, approach_steps=5.5)
    assert_same_run(gpu, cpu)
    obs = gpu.observables()
    if ratio < 1.0:   # sticks: what was dissipated is the snap-in's jump −U(δ ≈ 0) (no damping)
        jump = 4 * 2 ** (5 / 3) / 15 * SILICA.jkr_critical_force * SILICA.jkr_critical_overlap
        assert obs["contacts"] == 1 and obs["dissipated_normal"] == pytest.approx(jump, rel=0.02)
    else:             # rebounds at sqrt(v² − v_c²), the separation work W lost
        assert obs["contacts"] == 0 and v_rel == pytest.approx(V_C * np.sqrt(ratio ** 2 - 1.0), rel=0.02)
        assert obs["dissipated_normal"] == pytest.approx(0.25 * SILICA.mass * V_C ** 2, rel=0.03)


@pytest.mark.parametrize("speed", [1e-3, 1.0])
def test_sliding_spring_below_and_beyond_its_critical_displacement_on_cuda(speed):
    gpu, e0 = _sheared_pair(speed, 100, backend="cuda")
    cpu, _ = _sheared_pair(speed, 100)
    assert_same_run(gpu, cpu)
    obs = gpu.observables()
    kinetic0 = 0.25 * SILICA.mass * speed ** 2
    assert obs["contacts"] == 1 and abs(obs["total_energy"] - e0) < 1e-3 * kinetic0
    if speed < 0.01:  # ζ ≲ 1e-3 m/s · 5 ns ≪ ξ_s ≈ 0.5 nm: elastic
        assert obs["dissipated_sliding"] == 0.0
    else:
        assert obs["dissipated_sliding"] > 0.1 * kinetic0


def test_rolling_spring_yields_and_the_budget_closes_on_cuda():
    # spinning against each other at ω_r = 4e6 rad/s: the rolling spring loads to ξ_crit in
    # its first ξ_crit/R* of turn, then yields; the work is the yielded torque k_r ξ_crit R*
    # = 4 F_c ξ_crit times the rest of the turn (the spins slow by < 1e-3 meanwhile)
    sim = jkr_simulation(sheared_pair(0.0, spin=2e6), "cuda")
    e0 = sim.observables()["total_energy"]
    sim.run(100)
    obs = sim.observables()
    xi = SILICA.rolling_length
    turn = 4e6 * 100 * DT_JKR
    work = 4 * SILICA.jkr_critical_force * xi * (turn - xi / SILICA.reduced_radius)
    assert obs["contacts"] == 1 and obs["dissipated_rolling"] == pytest.approx(work, rel=0.01)
    assert abs(obs["total_energy"] - e0) < 1e-3 * work


def _spinning_aggregates():
    """Two 4-grain tree aggregates (bonds at the seed law's δ_eq: JKR contacts that ring),
    spinning, meeting obliquely at 1 m/s: their nearest grains 0.3 nm apart."""
    rng = np.random.default_rng(11)
    c = np.array([8 * R, 8 * R, 8 * R])
    a = tree_aggregate(4, rng, center=c - 2.5 * R * N_HAT + 0.4 * R * T_HAT)
    b = tree_aggregate(4, rng, center=c + 2.5 * R * N_HAT)
    gaps = np.linalg.norm(a[:, None] - b[None], axis=2) - 2 * R
    i, j = np.unravel_index(np.argmin(gaps), gaps.shape)
    along = np.dot(b[j] - a[i], N_HAT)   # close the nearest pair's gap along N_HAT to 0.3 nm
    b -= N_HAT * (along - np.sqrt(along ** 2 - (gaps[i, j] + 2 * R) ** 2 + (2 * R + 3e-10) ** 2))
    v = np.repeat([0.5 * N_HAT, -0.5 * N_HAT], 4, axis=0)
    w = np.repeat([[3e6, -1e6, 2e6], [-1e6, 2e6, 1e6]], 4, axis=0)
    return adem.State(np.concatenate([a, b]), R, adem.Box(16 * R, 16 * R), velocities=v, angular_velocities=w,
                      densities=SILICA.density)


def test_spinning_aggregate_collision_matches_the_cpu_through_a_rebuild_every_step():
    # every step a new list on both backends (the device's cell order anew): the springs'
    # history carried over (kernels.carry_history; the CPU's carried_history)
    gpu = jkr_simulation(_spinning_aggregates(), "cuda", rebuild_every_step=True)
    cpu = jkr_simulation(_spinning_aggregates(), rebuild_every_step=True)
    gpu.run(30)
    cpu.run(30)
    assert_same_run(gpu, cpu)
    obs = cpu.observables()
    assert obs["contacts"] >= 7 and gpu.rebuilds > 30 and obs["dissipated_sliding"] > 0.0  # (sliding springs yield)


def test_checkpoint_cpu_to_cuda_to_cpu_continues_with_the_per_pair_history(tmp_path):
    state = sheared_pair(1.0, spin=2e6)
    straight = jkr_simulation(state.copy())
    straight.run(150)
    first = jkr_simulation(state.copy())
    first.run(50)
    first.save(tmp_path / "cpu.h5")
    second = adem.Simulation.load(tmp_path / "cpu.h5", backend="cuda")
    assert second.backend == "cuda" and second.contact == JKR
    second.run(50)
    second.save(tmp_path / "cuda.h5")
    third = adem.Simulation.load(tmp_path / "cuda.h5", backend="cpu", threads=1)
    third.run(50)
    assert_same_run(third, straight)
    obs = straight.observables()
    assert min(obs["dissipated_sliding"], obs["dissipated_rolling"]) > 0.0   # the springs yield: history matters


def test_an_ensemble_of_two_jkr_bodies_runs_each_as_alone():
    states = [sheared_pair(1.0, spin=2e6), sheared_pair(0.5, spin=-1e6)]
    alone = [jkr_simulation(s.copy(), "cuda") for s in states]
    for sim in alone:
        sim.run(50)
    together = [jkr_simulation(s.copy(), "cuda") for s in states]
    adem.Ensemble(together).run(max_steps=50)
    for a, b in zip(together, alone):
        for name in ("positions", "velocities", "angular_velocities"):
            assert np.array_equal(getattr(a.state, name), getattr(b.state, name)), name
        assert a.observables()["total_energy"] == b.observables()["total_energy"]


def test_contact_forces_of_a_cuda_run_add_up_to_its_forces():
    # Simulation.contact_forces (the stress) from the CUDA engine's checkpoint arrays: its
    # pair_history seen from pair_i, as the CPU engine's (the sliding spring's sign)
    law = adem.Contact("jkr", "wada", wada=adem.model.material.WadaParameters(viscoelastic_time=1e-11))
    sim = jkr_simulation(sheared_pair(1.0, spin=2e6), "cuda", contact=law)
    sim.run(30)
    i, j, r, force = sim.contact_forces()   # force on j from i
    on = np.zeros((len(sim.state), 3))
    np.add.at(on, j, force)
    np.add.at(on, i, -force)
    assert len(i) == 1
    np.testing.assert_allclose(on, sim.forces, rtol=0, atol=1e-6 * np.abs(force).max())
