"""Measurements of model.md §6 as pure functions of positions, radii and velocities (SI units).

z is the distance from the wall surface, z = z_grain − z_wall.
"""
from .fits import (LinearFit, ProfileFit, VelocityLawFit, fit_linear_profile, fit_velocity_law,
                   linear_fit)
from .fragments import Fragments, contact_pairs, fragments
from .profiles import (body_length, filling_profile, global_filling, slice_edges, slice_index,
                       sphere_slice_volume)
from .rest import RestCheck, kinetic_plateau
from .wave import arrival_speed, front_arrivals, velocity_profile, wave_front, wave_speed

__all__ = ["LinearFit", "ProfileFit", "VelocityLawFit", "linear_fit", "fit_linear_profile",
           "fit_velocity_law", "Fragments", "contact_pairs", "fragments", "body_length",
           "filling_profile", "global_filling", "slice_edges", "slice_index", "sphere_slice_volume",
           "velocity_profile", "wave_front", "wave_speed", "RestCheck", "kinetic_plateau", "arrival_speed", "front_arrivals"]
