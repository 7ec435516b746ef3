"""A third contact law for tests/test_contact_law.py, registered by the test alone: the seed's
normal part without any friction, composed from the seed's parts in this one module."""
from collections import namedtuple

from adem.model.contact import closing_power, dmt_normal, elastic_energy, normal_force, pull_off_force  # noqa: F401
from adem.model.contact import parameters as seed_parameters
from adem.model.contact import ANTISYMMETRIC, HISTORY, N_HISTORY, history_of, reach, set_history  # noqa: F401
from adem.model.contact import reduced_radius, relative_motion, trapezoid_powers
from adem.model.layout import Result

FrictionlessParams = namedtuple("FrictionlessParams", ("modulus", "damping_time", "gamma_eff", "lever"))
Params = FrictionlessParams
MODULES = (__file__,)
COMPILED = ("history_of", "set_history", "relative_motion", "reduced_radius", "normal_force", "pull_off_force", "elastic_energy", "dmt_normal",
            "trapezoid_powers", "closing_power", "pair_interaction")


def parameters(material, lever, inv_bound, contact=None, r_max=None, r_min=None):
    p = seed_parameters(material, lever, inv_bound)
    return Params(p.modulus, p.damping_time, p.gamma_eff, p.lever)


def damping_constants(p):
    return 0.0, 0.0, 0.0


def pair_interaction(dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p, memory,
                     history, load_i, load_j, dt):
    (delta, nx, ny, nz, v_n, vtx, vty, vtz, wrx, wry, wrz, ww, li, lj) = relative_motion(
        dx, dy, dz, ri, rj, vix, viy, viz, vjx, vjy, vjz, wix, wiy, wiz, wjx, wjy, wjz, p.lever)
    fn = f_damp = e_el = e_ad = 0.0
    touching = delta > 0.0
    if touching:
        fn, f_damp, a, f_adh, e_el, e_ad = dmt_normal(delta, v_n, reduced_radius(ri, rj), p)
    p_n, p_s, p_r, p_w = trapezoid_powers(f_damp, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, v_n, vtx, vty, vtz, wrx, wry,
                                          wrz, ww, memory)
    flag = 1.0 if touching else 0.0
    overlap = max(delta, 0.0)
    return Result(force_x=-fn * nx, force_y=-fn * ny, force_z=-fn * nz, torque_i_x=0.0, torque_i_y=0.0,
                  torque_i_z=0.0, torque_j_x=0.0, torque_j_y=0.0, torque_j_z=0.0, elastic=e_el, adhesive=e_ad,
                  power_normal=p_n, power_sliding=p_s, power_rolling=p_r, power_twisting=p_w, overlap=overlap,
                  damping=f_damp, sliding_x=0.0, sliding_y=0.0, sliding_z=0.0, rolling_x=0.0, rolling_y=0.0,
                  rolling_z=0.0, twisting=0.0, in_contact=flag)
