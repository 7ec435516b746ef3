"""The CPU backend: Numba kernels (kernels.py), its neighbour list and grain order."""
from .engine import CpuEngine, default_threads

__all__ = ["CpuEngine", "default_threads"]
