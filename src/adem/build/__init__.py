"""Building bodies: porous aggregates (``shared/model.md`` §4) and the target wall (§5), SI units."""
from .aggregate import Body, BuildError, fractal_aggregate, fractal_dimension, porous_cuboid
from .body_io import load_body, save_body
from .wall import grain_wall

__all__ = ["Body", "BuildError", "porous_cuboid", "fractal_aggregate", "fractal_dimension",
           "grain_wall", "save_body", "load_body"]
