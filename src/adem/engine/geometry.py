"""Scalar geometry shared by the backends' neighbour lists (compiled by each: Numba CPU
and numba-cuda device functions)."""


def nearest_image(d, length):
    """(s, d + s·length): the periodic shift s ∈ {−1, 0, 1} [box lengths] that brings a
    separation d (of two coordinates in [0, length)) to its nearest image, and the
    shifted separation [m]."""
    s = 0
    if d > 0.5 * length:
        s = -1
    elif d < -0.5 * length:
        s = 1
    return s, d + s * length
