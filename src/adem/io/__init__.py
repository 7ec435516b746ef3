"""Readers and writers: LAMMPS/LIGGGHTS data files and dumps (OVITO), legacy VTK (ParaView)."""
from .lammps import read_lammps_data, write_lammps_data, write_lammps_dump
from .vtk import write_vtk

__all__ = ["read_lammps_data", "write_lammps_data", "write_lammps_dump", "write_vtk"]
