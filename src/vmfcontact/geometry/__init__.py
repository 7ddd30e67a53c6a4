"""Geometry shared across the package: frames on the sphere, normals, support planes, descriptors, the swept
hand's collisions. (Grasp poses and approach bins: :mod:`vmfcontact.grasp`.)"""

from vmfcontact.geometry.frames import orthonormal_basis

__all__ = ["orthonormal_basis"]
