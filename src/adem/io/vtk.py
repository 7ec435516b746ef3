"""Legacy-VTK export of grains for ParaView (SI units)."""
from __future__ import annotations

import numpy as np

from ..state import State
from ._format import contact_label, grain_types, rows

__all__ = ["write_vtk"]


def write_vtk(state: State, path, contact: dict | None = None) -> None:
    """Write ``state`` as an ASCII legacy-VTK unstructured grid of one vertex per grain.

    Points: the wrapped grain centres [m].  Point data: ``radius`` [m], ``id``, ``type``
    (1 mobile, 2 immobile), ``velocity`` [m/s] and ``angular_velocity`` [rad/s].  In
    ParaView, a Glyph filter (sphere, scale array ``radius``, scale factor 2) draws the grains.
    The title line names the contact law ``contact`` (adem.Contact.to_dict(); None: "not
    recorded"): its normal and friction parts only, as the title holds at most 256 characters.
    """
    n = state.n
    p, v, w = state.positions, state.velocities, state.angular_velocities
    vertices = np.column_stack([np.ones(n, np.int64), np.arange(n)])
    text = ("# vtk DataFile Version 3.0\n"
            f"adem grains ({n}); {contact_label(contact, brief=True)}\nASCII\nDATASET UNSTRUCTURED_GRID\n"
            f"POINTS {n} double\n" + rows(p[:, 0], p[:, 1], p[:, 2])
            + f"CELLS {n} {2 * n}\n" + rows(vertices[:, 0], vertices[:, 1])
            + f"CELL_TYPES {n}\n" + "1\n" * n                       # VTK_VERTEX
            + f"POINT_DATA {n}\n"
            + "SCALARS radius double 1\nLOOKUP_TABLE default\n" + rows(state.radii)
            + "SCALARS id long 1\nLOOKUP_TABLE default\n" + rows(state.ids)
            + "SCALARS type int 1\nLOOKUP_TABLE default\n" + rows(grain_types(state))
            + "VECTORS velocity double\n" + rows(v[:, 0], v[:, 1], v[:, 2])
            + "VECTORS angular_velocity double\n" + rows(w[:, 0], w[:, 1], w[:, 2]))
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
