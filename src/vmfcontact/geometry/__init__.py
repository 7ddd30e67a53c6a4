"""Geometry shared across the package: frames on the sphere, normals, support planes, descriptors, the swept
hand's collisions. (Grasp poses and approach bins: :mod:`vmfcontact.grasp`.)"""

from vmfcontact.geometry.frames import helper_axis_basis, orthonormal_basis

__all__ = ["helper_axis_basis", "orthonormal_basis"]
