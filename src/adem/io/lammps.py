"""LAMMPS / LIGGGHTS interop: data files (``read_data`` / ``write_data``) and text dumps.

Everything is SI (LAMMPS ``units si``): lengths in m, densities in kg/m³, velocities in
m/s, angular velocities in rad/s.

Data files use ``atom_style sphere`` (LAMMPS, header ``Atoms # sphere``) or
``atom_style granular`` (LIGGGHTS, header ``Atoms # granular``); both have the columns
``id type diameter density x y z`` with optional image flags ``ix iy iz``, and a
``Velocities`` section ``id vx vy vz wx wy wz``.

Atom types.  A :class:`~adem.state.State` has no type field, only ``immobile``.  On
writing, mobile grains get type 1 and immobile (wall) grains type 2 (``2 atom types``),
the convention of the benchmarks' LAMMPS inputs.  On reading, the grains whose type is in
``immobile_types`` become immobile; the type itself is not kept.
"""
from __future__ import annotations

import json
import math
import os
from typing import Iterable, NamedTuple, Sequence

import numpy as np

from .._version import __version__
from ..state import Box, State
from ._format import IMMOBILE_TYPE, MOBILE_TYPE, contact_label, grain_types, rows

__all__ = ["read_lammps_data", "write_lammps_data", "write_lammps_dump",
           "MOBILE_TYPE", "IMMOBILE_TYPE"]

_STYLES = ("sphere", "granular")


# --------------------------------------------------------------------------- reading
class _Line(NamedTuple):
    number: int     # 1-based line number in the file
    tokens: list    # whitespace-separated words before any '#'
    comment: str    # text after the first '#', stripped


class _Section(NamedTuple):
    line: _Line     # the keyword line ("Atoms # sphere")
    body: list      # its non-blank data lines


def _lines(path) -> list[_Line]:
    with open(path, encoding="utf-8") as f:
        text = f.read().splitlines()
    out = []
    for number, raw in enumerate(text, start=1):
        content, _, comment = raw.partition("#")
        out.append(_Line(number, content.split(), comment.strip()))
    return out


def _error(path, line: _Line | None, message: str) -> ValueError:
    where = f"{os.fspath(path)}" + (f", line {line.number}" if line is not None else "")
    return ValueError(f"LAMMPS data file {where}: {message}")


def _split(path, lines: list[_Line]) -> tuple[list[_Line], dict[str, _Section]]:
    """Header lines (after the title line) and the sections by keyword.

    A section starts at a line whose first word begins with a letter (header and data
    lines begin with numbers); its body is every non-blank line up to the next section.
    """
    header: list[_Line] = []
    sections: dict[str, _Section] = {}
    current = None
    for line in lines[1:]:
        if not line.tokens:
            continue
        if line.tokens[0][0].isalpha():
            name = " ".join(line.tokens)
            if name in sections:
                raise _error(path, line, f"section '{name}' appears twice")
            current = sections[name] = _Section(line, [])
        elif current is None:
            header.append(line)
        else:
            current.body.append(line)
    return header, sections


def _number(path, line: _Line, token: str, kind=float):
    try:
        return kind(token)
    except ValueError:
        raise _error(path, line, f"expected {'an integer' if kind is int else 'a number'}, "
                                 f"got {token!r}") from None


def _header(path, header: list[_Line]) -> dict:
    """``atoms``, ``atom types`` and ``(lo, hi)`` per axis from the header lines."""
    out: dict = {}
    for line in header:
        words = line.tokens
        if words[1:] == ["atoms"]:
            out["atoms"] = _number(path, line, words[0], int)
        elif words[1:] == ["atom", "types"]:
            out["atom types"] = _number(path, line, words[0], int)
        elif len(words) == 4 and words[2:] in (["xlo", "xhi"], ["ylo", "yhi"], ["zlo", "zhi"]):
            lo, hi = (_number(path, line, w) for w in words[:2])
            if not (math.isfinite(lo) and math.isfinite(hi) and hi > lo):
                raise _error(path, line, f"{words[2]} {words[3]} must be finite with hi > lo, got {lo} {hi}")
            out[words[2][0]] = (lo, hi)
        elif words[3:] == ["xy", "xz", "yz"]:
            if any(_number(path, line, w) != 0.0 for w in words[:3]):
                raise _error(path, line, "triclinic boxes are not supported (the box is orthogonal)")
    for key in ("atoms", "x", "y"):
        if key not in out:
            name = {"atoms": "'N atoms'", "x": "'xlo xhi'", "y": "'ylo yhi'"}[key]
            raise _error(path, None, f"the header has no {name} line")
    return out


_ATOM_COLUMNS = (("id", int), ("type", int), ("diameter", float), ("density", float),
                 ("x", float), ("y", float), ("z", float))
_IMAGE_COLUMNS = (("ix", int), ("iy", int), ("iz", int))
_VELOCITY_COLUMNS = (("id", int), ("vx", float), ("vy", float), ("vz", float),
                     ("wx", float), ("wy", float), ("wz", float))


def _table(path, section: _Section, columns: tuple) -> dict[str, np.ndarray]:
    """The section's rows parsed by ``columns`` ((name, int|float), ...): one array per name."""
    names = " ".join(name for name, _ in columns)
    values = []
    for line in section.body:
        if len(line.tokens) != len(columns):
            raise _error(path, line, f"a {section.line.tokens[0]} line needs {len(columns)} columns "
                                     f"({names}), got {len(line.tokens)}")
        values.append([_number(path, line, w, kind) for w, (_, kind) in zip(line.tokens, columns)])
    table = np.array(values, dtype=object).reshape(len(values), len(columns))
    out = {name: table[:, k].astype(np.int64 if kind is int else np.float64)
           for k, (name, kind) in enumerate(columns)}
    _require(path, section, ~np.isfinite(np.column_stack(
        [out[name] for name, kind in columns if kind is float])).all(axis=1), "non-finite value")
    _require(path, section, out["id"] <= 0, "atom ids must be positive integers")
    order = np.argsort(out["id"], kind="stable")
    repeated = np.zeros(len(values), bool)
    repeated[order[1:]] = out["id"][order][1:] == out["id"][order][:-1]
    _require(path, section, repeated, "this atom id appeared before in the section")
    return out


def _require(path, section: _Section, bad: np.ndarray, message: str) -> None:
    """Raise for the first row of ``section`` flagged in ``bad``."""
    if np.any(bad):
        raise _error(path, section.body[int(np.argmax(bad))], message)


def _atoms(path, section: _Section, n_atoms: int, n_types: int | None) -> dict[str, np.ndarray]:
    """Columns of the Atoms section (``id type diameter density x y z [ix iy iz]``)."""
    style = section.line.comment
    if style and style not in _STYLES:
        raise _error(path, section.line, f"atom style '{style}' is not supported (only {_STYLES})")
    if len(section.body) != n_atoms:
        raise _error(path, section.line,
                     f"the header says {n_atoms} atoms, the Atoms section has {len(section.body)} lines")
    with_images = bool(section.body) and len(section.body[0].tokens) == len(_ATOM_COLUMNS) + len(_IMAGE_COLUMNS)
    atoms = _table(path, section, _ATOM_COLUMNS + (_IMAGE_COLUMNS if with_images else ()))
    _require(path, section, (atoms["diameter"] <= 0) | (atoms["density"] <= 0),
             "diameter and density must be > 0")
    bad_type = atoms["type"] <= 0
    if n_types is not None:
        bad_type |= atoms["type"] > n_types
    _require(path, section, bad_type, f"atom type outside 1..{n_types or 'N'}")
    return atoms


def _velocities(path, section: _Section, ids: np.ndarray) -> dict[str, np.ndarray]:
    """Columns of the Velocities section, reordered to match the sorted atom ``ids``."""
    if len(section.body) != ids.size:
        raise _error(path, section.line, f"{ids.size} atoms but {len(section.body)} Velocities lines")
    table = _table(path, section, _VELOCITY_COLUMNS)
    _require(path, section, ~np.isin(table["id"], ids), "no atom has this id")
    order = np.argsort(table["id"])
    return {name: column[order] for name, column in table.items()}


def _stack(table: dict, names: tuple, n: int, dtype=np.float64) -> np.ndarray:
    """(n, len(names)) array of the named columns of ``table``; a missing column is zero."""
    return np.column_stack([table.get(name, np.zeros(n, dtype)) for name in names]).reshape(n, len(names))


def _wrap(coordinate: np.ndarray, lo: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """Shift to [0, length) from origin ``lo``; returns (wrapped, image shift)."""
    x = coordinate - lo
    shift = np.floor(x / length).astype(np.int64)
    x = x - shift * length
    over, under = x >= length, x < 0.0          # rounding at the edges
    x[over] -= length
    x[under] += length
    return x, shift + over - under


def read_lammps_data(path, immobile_types: Iterable[int] = (IMMOBILE_TYPE,)) -> State:
    """Read a LAMMPS/LIGGGHTS data file of spheres into a :class:`State` (SI units).

    The file needs the header lines ``N atoms``, ``xlo xhi`` and ``ylo yhi`` (``zlo zhi``
    and ``N atom types`` are read when present) and an ``Atoms`` section, styled
    ``# sphere``, ``# granular`` or unstyled (taken as sphere), with the columns
    ``id type diameter density x y z`` and optionally ``ix iy iz``; an optional
    ``Velocities`` section ``id vx vy vz wx wy wz``.  Other sections (``Masses``...) are
    skipped.  The triclinic tilt line is accepted only with zero tilts.

    Returns grains ordered by atom id (ids in ``State.ids``), radii = diameter/2 [m],
    ``immobile`` = type in ``immobile_types``; an immobile grain keeps the file's velocity
    (adem moves it at that velocity: prescribed motion) and no spin.  x and y are shifted
    by the box origin (xlo, ylo) so that x ∈ [0, lx), y ∈ [0, ly); a coordinate outside the
    box is wrapped into it and its image counter adjusted.  z is kept as in the file, and the open
    direction has no box: ``State.box.lz`` is None and the z image flag is ignored.

    Raises ValueError (with the line number) for a malformed file, duplicate ids, counts
    that disagree with the header, or a missing header line or Atoms section.
    """
    lines = _lines(path)
    if not lines:
        raise _error(path, None, "the file is empty")
    header_lines, sections = _split(path, lines)
    header = _header(path, header_lines)
    n = header["atoms"]
    if "Atoms" not in sections and n:
        raise _error(path, None, "no Atoms section")
    atoms = _atoms(path, sections.get("Atoms", _Section(_Line(0, ["Atoms"], ""), [])), n, header.get("atom types"))
    order = np.argsort(atoms["id"])
    atoms = {name: column[order] for name, column in atoms.items()}
    vel = _velocities(path, sections["Velocities"], atoms["id"]) if "Velocities" in sections else {}
    (xlo, xhi), (ylo, yhi) = header["x"], header["y"]
    box = Box(xhi - xlo, yhi - ylo)
    positions = _stack(atoms, ("x", "y", "z"), n)
    images = _stack(atoms, ("ix", "iy"), n, np.int64)
    for axis, (lo, length) in enumerate(((xlo, box.lx), (ylo, box.ly))):
        positions[:, axis], shift = _wrap(positions[:, axis], lo, length)
        images[:, axis] += shift
    return State(positions, atoms["diameter"] / 2.0, box, velocities=_stack(vel, ("vx", "vy", "vz"), n),
                 angular_velocities=_stack(vel, ("wx", "wy", "wz"), n), densities=atoms["density"],
                 immobile=np.isin(atoms["type"], list(immobile_types)), images=images, ids=atoms["id"])


# --------------------------------------------------------------------------- writing
def _box_bounds(state: State, zlo: float | None = None, zhi: float | None = None) -> list:
    """(lo, hi) [m] per axis: (0, L) along a periodic axis; along an open one the given
    bounds (z only) or bounds enclosing every grain (_open_bounds)."""
    out = []
    for axis in range(3):
        if state.box.periodic[axis]:
            out.append((0.0, float(state.box.lengths[axis])))
        else:
            out.append(_open_bounds(state, axis, *((zlo, zhi) if axis == 2 else (None, None))))
    return out


def _open_bounds(state: State, axis: int, zlo: float | None, zhi: float | None) -> tuple[float, float]:
    """Bounds [m] of an open axis: given ones are checked to hold every grain centre;
    missing ones enclose every grain surface with a margin of max(2 R_max, 10 % of the
    body's extent)."""
    z = state.positions[:, axis]
    if state.n == 0 and (zlo is None or zhi is None):
        raise ValueError("give zlo and zhi to write an empty state")
    if state.n:
        bottom, top = float(np.min(z - state.radii)), float(np.max(z + state.radii))
        margin = max(2.0 * float(np.max(state.radii)), 0.1 * (top - bottom))
        zlo = bottom - margin if zlo is None else float(zlo)
        zhi = top + margin if zhi is None else float(zhi)
    if not (math.isfinite(zlo) and math.isfinite(zhi) and zhi > zlo):
        raise ValueError(f"{'xyz'[axis]} bounds must be finite with hi > lo, got {zlo!r} {zhi!r}")
    if state.n and not (np.all(z >= zlo) and np.all(z < zhi)):
        raise ValueError(f"some grain centres lie outside [{'xyz'[axis]}lo, {'xyz'[axis]}hi) = [{zlo!r}, {zhi!r}) m; "
                         "LAMMPS would drop them")
    return zlo, zhi


def write_lammps_data(state: State, path, style: str = "sphere",
                      zlo: float | None = None, zhi: float | None = None, contact: dict | None = None) -> None:
    """Write ``state`` as a data file for LAMMPS (``style="sphere"``) or LIGGGHTS (``"granular"``).

    Types: 1 mobile, 2 immobile (``2 atom types``).  Box: ``0 lx xlo xhi``, ``0 ly ylo
    yhi`` and z bounds ``zlo``, ``zhi`` [m] (by default enclosing every grain with a
    margin of max(2 R_max, 10 % of the body height); given bounds must hold every centre).
    Atoms rows ``id type diameter density x y z ix iy 0`` and a ``Velocities`` section
    ``id vx vy vz wx wy wz``, all floats at full precision, so that
    :func:`read_lammps_data` gives back the same arrays bit for bit (for positions inside
    [0, lx) × [0, ly), as a State keeps them).  The title line names the contact law
    ``contact`` (adem.Contact.to_dict(); None: "not recorded"), as a comment would.
    """
    if style not in _STYLES:
        raise ValueError(f"style must be one of {_STYLES}, got {style!r}")
    (xlo, xhi), (ylo, yhi), (zlo, zhi) = _box_bounds(state, zlo, zhi)
    p, v, w, img = state.positions, state.velocities, state.angular_velocities, state.images
    text = (f"LAMMPS data file written by adem {__version__} (atom_style {style}, units si; "
            f"{contact_label(contact)})\n\n"
            f"{state.n} atoms\n2 atom types\n\n"
            f"{xlo!r} {xhi!r} xlo xhi\n{ylo!r} {yhi!r} ylo yhi\n{zlo!r} {zhi!r} zlo zhi\n\n"
            f"Atoms # {style}\n\n"
            + rows(state.ids, grain_types(state), 2.0 * state.radii, state.densities,
                    p[:, 0], p[:, 1], p[:, 2], img[:, 0], img[:, 1], img[:, 2])
            + "\nVelocities\n\n"
            + rows(state.ids, v[:, 0], v[:, 1], v[:, 2], w[:, 0], w[:, 1], w[:, 2]))
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)


def _dump_frame(state: State, step: int, time: float | None) -> str:
    bounds = _box_bounds(state)
    flags = " ".join("pp" if periodic else "ff" for periodic in state.box.periodic)
    p, v, w = state.positions, state.velocities, state.angular_velocities
    head = f"ITEM: TIME\n{time!r}\n" if time is not None else ""
    return (head + f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{state.n}\n"
            f"ITEM: BOX BOUNDS {flags}\n" + "".join(f"{lo!r} {hi!r}\n" for lo, hi in bounds)
            + "ITEM: ATOMS id type radius x y z vx vy vz wx wy wz\n"
            + rows(state.ids, grain_types(state), state.radii, p[:, 0], p[:, 1], p[:, 2],
                    v[:, 0], v[:, 1], v[:, 2], w[:, 0], w[:, 1], w[:, 2]))


def write_lammps_dump(frames: State | Sequence[State], path, steps: Sequence[int] | None = None,
                      times: Sequence[float] | None = None, contact: dict | None = None) -> None:
    """Write one or several states as a LAMMPS text dump (``dump custom``), e.g. for OVITO.

    Per frame: ``ITEM: TIME`` [s] (only if ``times`` is given, as LAMMPS writes it with
    ``dump_modify time yes``), ``ITEM: TIMESTEP`` (``steps``, default 0, 1, 2, ...),
    ``ITEM: NUMBER OF ATOMS``, ``ITEM: BOX BOUNDS pp pp ff`` (x, y the periodic box from 0,
    z enclosing the frame's grains with a margin, as in :func:`write_lammps_data`) and
    ``ITEM: ATOMS id type radius x y z vx vy vz wx wy wz`` (type 1 mobile, 2 immobile;
    wrapped positions [m], velocities [m/s], angular velocities [rad/s]).  A dump has no
    place for comments (readers such as OVITO refuse unknown ITEM lines), so the contact law
    ``contact`` (adem.Contact.to_dict(); None: "not recorded") goes into the sidecar
    ``<path>.json`` ({"contact": …, "contact_label": …, "written_by": …}).
    """
    frames = [frames] if isinstance(frames, State) else list(frames)
    steps = list(range(len(frames))) if steps is None else [int(s) for s in steps]
    times_list = [None] * len(frames) if times is None else [float(t) for t in times]
    if not (len(steps) == len(times_list) == len(frames)):
        raise ValueError(f"{len(frames)} frames need as many steps and times, got {len(steps)} steps"
                         + ("" if times is None else f" and {len(times_list)} times"))
    with open(path, "w", encoding="utf-8") as f:
        for state, step, time in zip(frames, steps, times_list):
            f.write(_dump_frame(state, step, time))
    with open(f"{path}.json", "w", encoding="utf-8") as f:
        json.dump({"contact": contact, "contact_label": contact_label(contact),
                   "written_by": f"adem {__version__}"}, f, indent=1)
