"""Engines behind one interface (base.Engine): ``cpu`` (Numba kernels) and ``cuda``
(numba-cuda kernels of the same contact law)."""
from __future__ import annotations

from .base import BackendUnavailable, Engine

BACKENDS = ("cpu", "cuda")

__all__ = ["BACKENDS", "BackendUnavailable", "Engine", "engine_class"]


def engine_class(backend: str) -> type:
    """The Engine class of a backend; BackendUnavailable if it cannot run here."""
    if backend == "cpu":
        from .cpu import CpuEngine
        return CpuEngine
    if backend == "cuda":
        from .cuda import CudaEngine, check_available
        check_available()
        return CudaEngine
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
