"""GTSAM factors for the hybrid view-birdification smoother (no torch, no hybrid_vb).

Every factory returns a ready gtsam factor; the custom ones are ``gtsam.CustomFactor``s whose
callbacks are the module-level pure error functions of each submodule.
"""

from .learned_prior import (
    gaussian_noise,
    make_ego_motion_factor,
    make_relative_position_factor,
    make_velocity_factor,
)
from .motion import (
    constant_velocity_error,
    make_constant_velocity_custom_factor,
    make_constant_velocity_factor,
)
from .reprojection import make_reprojection_factor, project_ground_points

__all__ = [
    "constant_velocity_error",
    "gaussian_noise",
    "make_constant_velocity_custom_factor",
    "make_constant_velocity_factor",
    "make_ego_motion_factor",
    "make_relative_position_factor",
    "make_reprojection_factor",
    "make_velocity_factor",
    "project_ground_points",
]
