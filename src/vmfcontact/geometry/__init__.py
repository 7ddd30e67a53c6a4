"""Geometry shared across the package: frames on the sphere (more lands here with grasp poses)."""

from vmfcontact.geometry.frames import orthonormal_basis

__all__ = ["orthonormal_basis"]
