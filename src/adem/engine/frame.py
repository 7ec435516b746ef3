"""The box frame both backends' kernels read: one float64 vector of FRAME entries per body
(the CPU engine's ``_frame``, a row of the CUDA engine's ``frame``), named here once.

Its entries: the periodic lengths L [m] (x, y, z; 0 along an open axis), the strain rates
e = d ln L / dt [1/s], the factors exp(e dt) of one step, the factors S = L / L_build since
the pair list was built, and the least S before the list may miss a pair (rebuild_scale).
A deforming box maps positions affinely: each step's drift is x ← x exp(e dt) + v dt (v the
peculiar velocity, relative to the flow e ⊙ x), and the contact law sees the relative
velocity u_j − u_i + e ⊙ r_ij.  With e = 0 every factor is 1.0 exactly and the arithmetic
is that of a fixed box.

The offsets are compiled into the kernels as constants: the CPU kernels' Numba cache is
dropped when this file changes (adem.engine.cpu.kernels._drop_stale_cache).
"""
from __future__ import annotations

import numpy as np

LENGTHS, RATES, FACTORS, SCALES, REBUILD_SCALE = 0, 3, 6, 9, 12
FRAME = 13

__all__ = ["FACTORS", "FRAME", "LENGTHS", "RATES", "REBUILD_SCALE", "SCALES", "new_frame", "set_rates"]


def new_frame(lengths) -> np.ndarray:
    """A box frame (above) of the lengths [m], fixed (set_rates makes it deform), S = 1."""
    frame = np.zeros(FRAME)
    frame[LENGTHS:LENGTHS + 3] = lengths
    frame[FACTORS:FACTORS + 3] = 1.0
    frame[SCALES:SCALES + 3] = 1.0
    return frame


def set_rates(frame: np.ndarray, rates, dt: float, skin: float, r_max: float) -> float:
    """Make a box ``frame`` deform at ``rates`` (3,) [1/s] from now on; returns the largest
    distance [m] a grain may move from its mapped place before the list is rebuilt.  While
    the box deforms that is skin/4, and the list is also rebuilt once the box has shrunk
    until (1 − S)(2 R_max + skin) = skin/2: a pair's distance then has changed by at most the
    skin.  Fixed: skin/2, as ever."""
    rates = np.asarray(rates, dtype=np.float64)
    deforming = bool(np.any(rates != 0.0))
    frame[RATES:RATES + 3] = rates
    frame[FACTORS:FACTORS + 3] = np.exp(rates * dt)
    frame[REBUILD_SCALE] = 1.0 - 0.5 * skin / (2.0 * r_max + skin) if deforming else 0.0
    return (0.25 if deforming else 0.5) * skin
