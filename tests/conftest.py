"""Test-session settings: the CUDA backend's tests run on Numba's CUDA simulator (no GPU
needed) unless NUMBA_ENABLE_CUDASIM=0 is set to test a real GPU.  Set before Numba loads."""
import os

os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")
