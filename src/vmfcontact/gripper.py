"""The gripper's dimensions: one frozen :class:`Gripper`, the Franka hand :data:`FRANKA` (numpy only, so that
light modules such as the scene file format can read it). Grasp poses built from it: :mod:`vmfcontact.grasp`;
the simulated hand: :mod:`vmfcontact.sim.gripper`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Gripper", "FRANKA"]


@dataclass(frozen=True)
class Gripper:
    """A parallel-jaw gripper (metres; gripper frame x = closing direction, z = approach).

    depth: hand origin to the fingers' contact line along z (the Contact-GraspNet convention);
    max_width: the largest opening (openings are clipped to it); finger_joint_z: z of the finger joints
    (the fingers' base; each finger's inner face sits at +-opening/2). The rest is the hand as boxes for the
    swept collision test (:mod:`vmfcontact.geometry.collision`).

    Franka values (:data:`FRANKA`), measured from pybullet_data's
    ``franka_panda/meshes/collision/{hand,finger}.obj`` (the meshes that
    :class:`vmfcontact.sim.gripper.FrankaHand` collides with), axes mapped from that hand frame
    (x', y' = opening, z; same origin) by x = y', y = -x'; bounds rounded outwards to 0.1 mm:

    - finger.obj spans x' [-0.01048, 0.01049], y' [-0.00013, 0.02640], z [0.00013, 0.05385] in its link
      frame, which sits at z = ``finger_joint_z`` = 0.0584 with its inner face (y' = 0) at q = opening/2. So
      a finger is ``finger_thickness`` = 0.0265 thick along x (from its inner face outwards),
      ``finger_half_width`` = 0.0105 along y, and spans z ``finger_z`` = (0.0585, 0.1123); the contact
      line (z = ``depth`` = 0.1034) runs 9 mm below the fingertips. Near the tip the mesh pokes
      0.13 mm past the inner face into the opening: ignored, so that the faces sit at +-opening/2.
    - hand.obj spans x' [-0.03164, 0.03162], y' [-0.10399, 0.10043], z [-0.02592, 0.06596]: the palm is
      ``palm_half_x`` = 0.1040 along x (the larger side, made symmetric), ``palm_half_y`` = 0.0317 along
      y, and spans z ``palm_z`` = (-0.0260, 0.0660), overlapping the fingers' base.
    - ``max_width`` = 0.08: the simulated hand's fingers travel 0.04 m each.

    pybullet collides each mesh as its convex hull, whose bounding box these are: the boxes hold every
    point of the simulated hand (but that 0.13 mm sliver), and more. pybullet adds its own ~1 mm
    collision margin around the hulls.
    """

    depth: float = 0.1034
    max_width: float = 0.08
    finger_joint_z: float = 0.0584
    finger_thickness: float = 0.0265
    finger_half_width: float = 0.0105
    finger_z: tuple[float, float] = (0.0585, 0.1123)
    palm_half_x: float = 0.1040
    palm_half_y: float = 0.0317
    palm_z: tuple[float, float] = (-0.0260, 0.0660)

    def boxes(
        self, openings: np.ndarray, clearance: float = 0.0, margin: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners, each ``(G, 3, 3)`` float64 (grasp, box, axis), of the swept boxes.

        openings ``(G,)`` m (clipped to ``[0, max_width]``). Box 0: the +x finger, box 1: the -x finger,
        box 2: the palm; z ranges extended by ``clearance`` m towards -z, all sides grown by ``margin`` m.
        A point is inside box k when ``lo[k] <= x <= hi[k]`` on every axis.
        """
        half = np.clip(np.asarray(openings, dtype=np.float64), 0.0, self.max_width) / 2
        g = len(half)
        lo, hi = np.empty((g, 3, 3)), np.empty((g, 3, 3))
        lo[:, 0, 0], hi[:, 0, 0] = half, half + self.finger_thickness
        lo[:, 1, 0], hi[:, 1, 0] = -half - self.finger_thickness, -half
        lo[:, :2, 1], hi[:, :2, 1] = -self.finger_half_width, self.finger_half_width
        lo[:, :2, 2], hi[:, :2, 2] = self.finger_z
        lo[:, 2] = -self.palm_half_x, -self.palm_half_y, self.palm_z[0]
        hi[:, 2] = self.palm_half_x, self.palm_half_y, self.palm_z[1]
        lo[:, :, 2] -= clearance
        return lo - margin, hi + margin


FRANKA = Gripper()
