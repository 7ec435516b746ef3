"""The CUDA backend: numba-cuda kernels of the same contact law (kernels.py), one GPU.

Needs the ``numba-cuda`` package and a usable NVIDIA GPU, or Numba's CUDA simulator
(``NUMBA_ENABLE_CUDASIM=1``, slow: for tests of a few dozen grains).
"""
from __future__ import annotations

from ..base import BackendUnavailable


def check_available() -> None:
    """BackendUnavailable, naming the setting, unless numba-cuda and a GPU (or the
    simulator) are there."""
    try:
        import numba_cuda  # noqa: F401
        from numba import cuda
    except ImportError as exc:
        raise BackendUnavailable(
            f"backend = 'cuda' ([run] backend in a run configuration) needs the numba-cuda package "
            f"(pip install 'adhesive-dem[cuda]'): {exc}") from None
    if not cuda.is_available():
        raise BackendUnavailable(
            "backend = 'cuda' ([run] backend in a run configuration): no usable CUDA GPU here "
            "(numba.cuda.is_available() is False); use backend = 'cpu'")


def __getattr__(name):
    if name == "CudaEngine":  # imported on demand: numba-cuda is optional
        from .engine import CudaEngine
        return CudaEngine
    raise AttributeError(name)
