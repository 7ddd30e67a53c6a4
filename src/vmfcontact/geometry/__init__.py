"""Geometry shared across the package: frames on the sphere, approach bins, grasp poses."""

from vmfcontact.geometry.frames import orthonormal_basis
from vmfcontact.geometry.grasp import (
    FRANKA_DEPTH,
    approach_bins,
    approach_frame,
    contact_grasp_to_pose,
    pose_to_contact_grasp,
)

__all__ = [
    "orthonormal_basis",
    "FRANKA_DEPTH",
    "approach_bins",
    "approach_frame",
    "contact_grasp_to_pose",
    "pose_to_contact_grasp",
]
