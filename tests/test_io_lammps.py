"""LAMMPS/LIGGGHTS data files, text dumps and legacy VTK: round trips, hand-written files, errors."""
import shutil
import subprocess

import numpy as np
import pytest

from adem import Box, State
from adem.io import read_lammps_data, write_lammps_data, write_lammps_dump, write_vtk

R = 0.76e-6
ARRAYS = ("positions", "velocities", "angular_velocities", "radii", "densities", "immobile", "images", "ids")


def random_state(n=40, seed=0, ids=None):
    rng = np.random.default_rng(seed)
    box = Box(50 * R, 40 * R)
    positions = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, 100 * R]
    immobile = np.zeros(n, bool)
    immobile[: n // 4] = True
    return State(positions, R * rng.uniform(0.8, 1.2, n), box, velocities=rng.normal(0, 0.2, (n, 3)),
                 angular_velocities=rng.normal(0, 1e5, (n, 3)), densities=rng.uniform(1900, 2100, n),
                 immobile=immobile, images=rng.integers(-3, 4, (n, 2)), ids=ids)


def assert_same_state(a, b):
    assert (a.box.lx, a.box.ly) == (b.box.lx, b.box.ly)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("style", ["sphere", "granular"])
def test_data_file_round_trip_is_bitwise(tmp_path, style):
    state = random_state(ids=np.sort(np.random.default_rng(1).choice(10_000, 40, replace=False)) + 1)
    path = tmp_path / "body.data"
    write_lammps_data(state, path, style=style)
    assert f"Atoms # {style}" in path.read_text()
    assert_same_state(read_lammps_data(path), state)


def test_reading_orders_grains_by_atom_id(tmp_path):
    ids = np.random.default_rng(2).permutation(40) + 1
    state = random_state(ids=ids)
    write_lammps_data(state, tmp_path / "body.data")
    back = read_lammps_data(tmp_path / "body.data")
    order = np.argsort(ids)
    assert_same_state(back, state.subset(order))


def test_written_z_bounds_enclose_the_grains_and_given_bounds_are_checked(tmp_path):
    state = random_state()
    write_lammps_data(state, tmp_path / "a.data")
    line = next(ln for ln in (tmp_path / "a.data").read_text().splitlines() if ln.endswith("zlo zhi"))
    zlo, zhi = map(float, line.split()[:2])
    z, r = state.positions[:, 2], state.radii
    assert zlo < np.min(z - r) and zhi > np.max(z + r)
    write_lammps_data(state, tmp_path / "b.data", zlo=-1e-3, zhi=1e-3)
    assert "-0.001 0.001 zlo zhi" in (tmp_path / "b.data").read_text()
    with pytest.raises(ValueError, match="outside"):
        write_lammps_data(state, tmp_path / "c.data", zlo=np.max(z) - R)
    with pytest.raises(ValueError, match="style"):
        write_lammps_data(state, tmp_path / "d.data", style="atomic")
    with pytest.raises(ValueError, match="empty"):
        write_lammps_data(state.subset(np.zeros(len(state), bool)), tmp_path / "e.data")


HEADER = """# a small granular body

3 atoms
2 atom types

-5e-6 5e-6 xlo xhi
0 8e-6 ylo yhi
-1e-6 2e-5 zlo zhi
{masses}
Atoms # {style}

"""
MASSES = """
Masses

1 3.7e-15
2 3.7e-15
"""
ATOMS = ["3 2 1.52e-6 2000 -4e-6 1e-6 0.0", "1 1 1.52e-6 2500 6e-6 2e-6 3e-6", "2 1 1.6e-6 2000 0 7e-6 5e-6"]
IMAGES = [" 0 0 0", " 2 -1 0", " 0 1 7"]
VELOCITIES = """
Velocities

2 0 0 -0.2 0 0 0
1 0.1 0.2 -0.3 1 2 3
3 5 5 5 5 5 5
"""


def small_file(tmp_path, style="sphere", images=False, velocities=False, masses=False):
    rows = [a + (i if images else "") for a, i in zip(ATOMS, IMAGES)]
    path = tmp_path / "small.data"
    path.write_text(HEADER.format(style=style, masses=MASSES if masses else "")
                    + "\n".join(rows) + "\n" + (VELOCITIES if velocities else ""))
    return path


@pytest.mark.parametrize("style", ["sphere", "granular"])
@pytest.mark.parametrize("images", [False, True])
@pytest.mark.parametrize("velocities", [False, True])
def test_reading_a_hand_written_file(tmp_path, style, images, velocities):
    state = read_lammps_data(small_file(tmp_path, style, images, velocities, masses=images))
    np.testing.assert_array_equal(state.ids, [1, 2, 3])
    assert state.box.lx == pytest.approx(10e-6) and state.box.ly == 8e-6 and state.box.lz is None
    # origin (xlo, ylo) moves to 0; x = 6e-6 lies past xhi and wraps with one more image
    np.testing.assert_allclose(state.positions, [[1e-6, 2e-6, 3e-6], [5e-6, 7e-6, 5e-6], [1e-6, 1e-6, 0.0]],
                               rtol=1e-12, atol=1e-21)
    np.testing.assert_array_equal(state.images, ([[3, -1, 0], [0, 1, 0], [0, 0, 0]] if images else
                                                 [[1, 0, 0], [0, 0, 0], [0, 0, 0]]))
    np.testing.assert_array_equal(state.radii, [0.76e-6, 0.8e-6, 0.76e-6])
    np.testing.assert_array_equal(state.densities, [2500, 2000, 2000])
    np.testing.assert_array_equal(state.immobile, [False, False, True])
    expected_v = [[0.1, 0.2, -0.3], [0, 0, -0.2], [5, 5, 5]] if velocities else np.zeros((3, 3))
    np.testing.assert_array_equal(state.velocities, expected_v)   # immobile grain 3: prescribed motion
    np.testing.assert_array_equal(state.angular_velocities[0], [1, 2, 3] if velocities else [0, 0, 0])
    np.testing.assert_array_equal(state.angular_velocities[2], [0, 0, 0])  # an immobile grain does not spin


def test_immobile_types_are_chosen_by_the_caller(tmp_path):
    state = read_lammps_data(small_file(tmp_path), immobile_types=(1,))
    np.testing.assert_array_equal(state.immobile, [True, True, False])


def test_a_file_without_style_comment_is_read_as_sphere(tmp_path):
    path = small_file(tmp_path, images=True)
    path.write_text(path.read_text().replace("Atoms # sphere", "Atoms"))
    assert len(read_lammps_data(path)) == 3


def edit(text, old, new):
    assert old in text
    return text.replace(old, new, 1)


ERRORS = {   # name: (edit of the small file with velocities, message pattern)
    "duplicate id": (("2 1 1.6e-6", "1 1 1.6e-6"), r"line 14: this atom id appeared before"),
    "bad number": (("2500", "2.5e3x"), r"line 13: expected a number, got '2.5e3x'"),
    "bad integer id": (("3 2 1.52e-6", "3.0 2 1.52e-6"), r"line 12: expected an integer"),
    "column count": (("0 7e-6 5e-6", "0 7e-6"), r"line 14: a Atoms line needs 7 columns"),
    "mixed image flags": (("0 7e-6 5e-6", "0 7e-6 5e-6 0 0 0"), r"line 14: a Atoms line needs 7 columns"),
    "atom count": (("3 atoms", "4 atoms"), r"line 10: the header says 4 atoms, the Atoms section has 3"),
    "no atoms section": (("Atoms # sphere", "Bodies"), r"no Atoms section"),
    "no x bounds": (("xlo xhi", "xlo xhix"), r"no 'xlo xhi' line"),
    "empty box": (("-5e-6 5e-6 xlo", "5e-6 5e-6 xlo"), r"line 6: xlo xhi must be finite with hi > lo"),
    "unsupported style": (("Atoms # sphere", "Atoms # atomic"), r"line 10: atom style 'atomic'"),
    "zero diameter": (("1.6e-6", "0.0"), r"line 14: diameter and density must be > 0"),
    "bad type": (("3 2 1.52e-6", "3 3 1.52e-6"), r"line 12: atom type outside 1\.\.2"),
    "non-finite": (("6e-6 2e-6 3e-6", "6e-6 nan 3e-6"), r"line 13: non-finite value"),
    "velocity id": (("3 5 5 5", "4 5 5 5"), r"line 20: no atom has this id"),
    "velocity columns": (("3 5 5 5 5 5 5", "3 5 5 5 5 5"), r"line 20: a Velocities line needs 7 columns"),
    "velocity count": (("3 5 5 5 5 5 5", ""), r"line 16: 3 atoms but 2 Velocities lines"),
    "duplicate section": (("Velocities\n", "Atoms # sphere\n"), r"line 16: section 'Atoms' appears twice"),
    "triclinic": (("-1e-6 2e-5 zlo zhi", "-1e-6 2e-5 zlo zhi\n0.1 0 0 xy xz yz"), r"triclinic"),
}


@pytest.mark.parametrize("case", ERRORS)
def test_malformed_files_raise_with_the_line_number(tmp_path, case):
    (old, new), message = ERRORS[case]
    path = small_file(tmp_path, velocities=True)
    path.write_text(edit(path.read_text(), old, new))
    with pytest.raises(ValueError, match=message):
        read_lammps_data(path)


def test_empty_file_raises(tmp_path):
    (tmp_path / "e.data").write_text("")
    with pytest.raises(ValueError, match="empty"):
        read_lammps_data(tmp_path / "e.data")


def parse_dump(text):
    frames, lines = [], text.splitlines()
    k = 0
    while k < len(lines):
        frame = {}
        if lines[k] == "ITEM: TIME":
            frame["time"] = float(lines[k + 1])
            k += 2
        assert lines[k] == "ITEM: TIMESTEP" and lines[k + 2] == "ITEM: NUMBER OF ATOMS"
        frame["step"], n = int(lines[k + 1]), int(lines[k + 3])
        assert lines[k + 4] == "ITEM: BOX BOUNDS pp pp ff"
        frame["bounds"] = np.array([lines[k + 5 + a].split() for a in range(3)], float)
        assert lines[k + 8] == "ITEM: ATOMS id type radius x y z vx vy vz wx wy wz"
        frame["atoms"] = np.array([ln.split() for ln in lines[k + 9:k + 9 + n]], float)
        frames.append(frame)
        k += 9 + n
    return frames


def test_dump_frames_carry_steps_times_box_and_atoms(tmp_path):
    a, b = random_state(seed=3), random_state(seed=4)
    write_lammps_dump([a, b], tmp_path / "run.dump", steps=[0, 20_000], times=[0.0, 1e-6])
    frames = parse_dump((tmp_path / "run.dump").read_text())
    assert [f["step"] for f in frames] == [0, 20_000] and [f["time"] for f in frames] == [0.0, 1e-6]
    for frame, state in zip(frames, (a, b)):
        np.testing.assert_array_equal(frame["bounds"][:2], [[0, state.box.lx], [0, state.box.ly]])
        atoms = frame["atoms"]
        np.testing.assert_array_equal(atoms[:, 0], state.ids)
        np.testing.assert_array_equal(atoms[:, 1], np.where(state.immobile, 2, 1))
        np.testing.assert_array_equal(atoms[:, 2], state.radii)
        np.testing.assert_array_equal(atoms[:, 3:6], state.positions)
        np.testing.assert_array_equal(atoms[:, 6:9], state.velocities)
        np.testing.assert_array_equal(atoms[:, 9:12], state.angular_velocities)


def test_dump_of_one_state_without_times(tmp_path):
    write_lammps_dump(random_state(), tmp_path / "one.dump")
    (frame,) = parse_dump((tmp_path / "one.dump").read_text())
    assert frame["step"] == 0 and "time" not in frame
    with pytest.raises(ValueError, match="steps"):
        write_lammps_dump([random_state()] * 2, tmp_path / "bad.dump", steps=[1])


def test_vtk_file_lists_points_vertices_and_arrays(tmp_path):
    state = random_state(n=5)
    write_vtk(state, tmp_path / "g.vtk")
    lines = (tmp_path / "g.vtk").read_text().splitlines()
    assert lines[0].startswith("# vtk DataFile") and lines[3] == "DATASET UNSTRUCTURED_GRID"
    assert lines[4] == "POINTS 5 double"
    np.testing.assert_array_equal(np.array([ln.split() for ln in lines[5:10]], float), state.positions)
    assert lines[10] == "CELLS 5 10" and lines[16] == "CELL_TYPES 5" and lines[22] == "POINT_DATA 5"
    for header in ("SCALARS radius double 1", "SCALARS id long 1", "SCALARS type int 1",
                   "VECTORS velocity double", "VECTORS angular_velocity double"):
        assert header in lines
    k = lines.index("VECTORS velocity double")
    np.testing.assert_array_equal(np.array([ln.split() for ln in lines[k + 1:k + 6]], float), state.velocities)


PVPYTHON = """
import sys
from paraview.simple import LegacyVTKReader, servermanager
data = servermanager.Fetch(LegacyVTKReader(FileNames=[sys.argv[1]]))
pd = data.GetPointData()
print(data.GetNumberOfPoints(), data.GetNumberOfCells(), pd.GetArray("velocity").GetTuple3(2)[2],
      pd.GetArray("radius").GetValue(2), int(pd.GetArray("id").GetValue(2)))
"""


@pytest.mark.skipif(shutil.which("pvpython") is None, reason="ParaView's pvpython is not installed")
def test_paraview_reads_the_vtk_file(tmp_path):
    state = random_state(n=7)
    write_vtk(state, tmp_path / "g.vtk")
    (tmp_path / "read.py").write_text(PVPYTHON)
    out = subprocess.run(["pvpython", str(tmp_path / "read.py"), str(tmp_path / "g.vtk")], capture_output=True,
                         text=True, timeout=120, check=True).stdout.split()
    assert out[-5:] == ["7", "7", repr(float(state.velocities[2, 2])), repr(float(state.radii[2])), str(state.ids[2])]


PEER_INPUT = """units si
atom_style {style}
boundary p p f
read_data in.data
write_data out.data
"""


@pytest.mark.parametrize("program, style", [("lmp", "sphere"), ("liggghts", "granular")])
def test_peer_code_reads_our_file_and_writes_it_back(tmp_path, program, style):
    if shutil.which(program) is None:
        pytest.skip(f"{program} is not installed")
    state = random_state(n=30, seed=5, ids=np.arange(30) * 3 + 7)
    write_lammps_data(state, tmp_path / "in.data", style=style)
    (tmp_path / "in.lmp").write_text(PEER_INPUT.format(style=style))
    subprocess.run([program, "-in", "in.lmp", "-log", "none", "-screen", "none"], cwd=tmp_path,
                   timeout=120, check=True)
    back = read_lammps_data(tmp_path / "out.data")
    np.testing.assert_array_equal(back.positions, state.positions)
    for name in ("ids", "images", "immobile", "radii", "velocities", "angular_velocities"):
        np.testing.assert_array_equal(getattr(back, name), getattr(state, name), err_msg=name)
    np.testing.assert_allclose(back.densities, state.densities, rtol=1e-14)   # LAMMPS keeps the mass


def test_written_files_carry_the_contact_law(tmp_path):
    import json

    from adem import Contact
    from adem.build import bpca_aggregate, save_body
    from adem.cli import main
    from adem.model.material import WadaParameters

    law = Contact("jkr", "wada", wada=WadaParameters.seizinger2012())
    body = bpca_aggregate(12, 1, contact=law)
    assert body.parameters["contact"] == law.to_dict()
    save_body(body, tmp_path / "body.h5")
    assert main(["export", str(tmp_path / "body.h5"), "--format", "lammps-data", "--output",
                 str(tmp_path / "body.data")]) == 0
    title = (tmp_path / "body.data").read_text().splitlines()[0]
    assert "contact law: normal = jkr, friction = wada" in title and '"rolling_stiffness_scale": 8.0' in title
    assert read_lammps_data(tmp_path / "body.data").n == 12          # still a data file LAMMPS reads
    write_vtk(body.state, tmp_path / "g.vtk", contact=law.to_dict())
    vtk_title = (tmp_path / "g.vtk").read_text().splitlines()[1]
    assert vtk_title.endswith("contact law: normal = jkr, friction = wada") and len(vtk_title) <= 256
    write_lammps_dump(body.state, tmp_path / "f.dump", contact=law.to_dict())
    side = json.loads((tmp_path / "f.dump.json").read_text())
    assert side["contact"] == law.to_dict() and side["contact_label"].startswith("contact law: normal = jkr")
    assert (tmp_path / "f.dump").read_text().startswith("ITEM: TIMESTEP")
    write_vtk(body.state, tmp_path / "n.vtk")
    assert (tmp_path / "n.vtk").read_text().splitlines()[1].endswith("contact law: not recorded")
