"""Compiled kernels: neighbour lists and the time-stepping loop (CPU, Numba)."""
