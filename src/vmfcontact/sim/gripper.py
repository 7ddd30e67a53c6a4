"""A free-floating Franka hand (pybullet_data ``franka_panda`` meshes) for collision checks and grasp trials.

Hand frame: z = approach, y = finger opening direction (left finger moves along +y), x = y cross z; the
finger joints sit at z = ``FRANKA.finger_joint_z`` (0.0584) and each finger's inner face is at |y| = q
(joint position), so the opening is 2q, at most ``FRANKA.max_width`` (0.08 m). The finger-pad centre line
is ``FRANKA.depth`` = 0.1034 m along z (:mod:`vmfcontact.gripper`).

A contact grasp ``(c, b, a, w)`` (contact, unit baseline towards the other contact, unit approach, width)
places the hand at ``t = c + (w/2) b - depth a`` with rotation columns ``[b x a, b, a]``
(:func:`vmfcontact.grasp.hand_pose`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as p
from scipy.spatial.transform import Rotation

from ..grasp import hand_pose, hand_pose_from_grasp_pose
from ..gripper import FRANKA

__all__ = ["FrankaHand", "grasp_and_lift", "execute_grasp", "hand_pose", "hand_pose_from_grasp_pose"]


def _mesh_dir() -> Path:
    import pybullet_data

    return Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes" / "collision"


class FrankaHand:
    """The hand as a pybullet multibody (base = hand, two prismatic finger links) in a given client."""

    def __init__(self, cid: int, dynamic: bool = False, visual: bool = False) -> None:
        """``visual``: give the hand visual shapes (its collision meshes, grey) so that renders show it."""
        self.cid = cid
        d = _mesh_dir()
        hand = p.createCollisionShape(p.GEOM_MESH, fileName=str(d / "hand.obj"), physicsClientId=cid)
        finger = p.createCollisionShape(p.GEOM_MESH, fileName=str(d / "finger.obj"), physicsClientId=cid)
        finger_r = p.createCollisionShape(
            p.GEOM_MESH,
            fileName=str(d / "finger.obj"),
            collisionFrameOrientation=p.getQuaternionFromEuler([0, 0, np.pi]),
            physicsClientId=cid,
        )
        vis = [-1, -1, -1]
        if visual:
            grey = [0.55, 0.55, 0.6, 1.0]
            vis = [
                p.createVisualShape(
                    p.GEOM_MESH,
                    fileName=str(d / name),
                    rgbaColor=grey,
                    physicsClientId=cid,
                    visualFrameOrientation=p.getQuaternionFromEuler([0, 0, yaw]),
                )
                for name, yaw in (("hand.obj", 0), ("finger.obj", 0), ("finger.obj", np.pi))
            ]
        self.body = p.createMultiBody(
            baseMass=0.81 if dynamic else 0.0,
            baseCollisionShapeIndex=hand,
            baseVisualShapeIndex=vis[0],
            basePosition=[0, 0, 10],
            linkMasses=[0.1, 0.1],
            linkCollisionShapeIndices=[finger, finger_r],
            linkVisualShapeIndices=vis[1:],
            linkPositions=[[0, 0, FRANKA.finger_joint_z], [0, 0, FRANKA.finger_joint_z]],
            linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0.01, 0.02], [0, -0.01, 0.02]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_PRISMATIC],
            linkJointAxis=[[0, 1, 0], [0, -1, 0]],
            physicsClientId=cid,
        )
        for j in (-1, 0, 1):
            p.changeDynamics(self.body, j, lateralFriction=1.0, spinningFriction=0.1, physicsClientId=cid)
        for j in (0, 1):
            p.changeDynamics(self.body, j, jointLowerLimit=0.0, jointUpperLimit=0.04, physicsClientId=cid)
        self.constraint: int | None = None

    def set_pose(self, R: np.ndarray, t: np.ndarray, width: float) -> None:
        """Teleport the hand to rotation R, position t (m) with the fingers opened to ``width`` m."""
        q = Rotation.from_matrix(R).as_quat()
        p.resetBasePositionAndOrientation(self.body, t.tolist(), q.tolist(), physicsClientId=self.cid)
        for j in (0, 1):
            p.resetJointState(self.body, j, min(width, FRANKA.max_width) / 2, physicsClientId=self.cid)

    def remove(self) -> None:
        """Delete the hand (and its holding constraint) from the client."""
        if self.constraint is not None:
            p.removeConstraint(self.constraint, physicsClientId=self.cid)
            self.constraint = None
        p.removeBody(self.body, physicsClientId=self.cid)

    def collides(self, others: list[int], margin: float = 0.0) -> bool:
        """True if the hand penetrates (or comes within ``margin`` m of) any body in ``others``."""
        return any(
            pt[8] < margin
            for o in others
            for pt in p.getClosestPoints(self.body, o, margin, physicsClientId=self.cid)
        )

    def overlapping(self, candidates: set[int], margin: float = 0.0) -> list[int]:
        """The bodies in ``candidates`` whose AABB overlaps the hand's grown by ``margin`` m (a cheap broad
        phase)."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for j in (-1, 0, 1):
            a, b = p.getAABB(self.body, j, physicsClientId=self.cid)
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        lo, hi = lo - margin, hi + margin
        hits = p.getOverlappingObjects(lo.tolist(), hi.tolist(), physicsClientId=self.cid) or []
        return sorted({h[0] for h in hits if h[0] in candidates})

    # --- grasp trials (dynamic hand) -------------------------------------------------------------

    def hold(self, R: np.ndarray, t: np.ndarray) -> None:
        """Pin the (dynamic) hand at a pose with a fixed constraint; later calls move the target."""
        q = Rotation.from_matrix(R).as_quat().tolist()
        if self.constraint is None:
            self.constraint = p.createConstraint(
                self.body,
                -1,
                -1,
                -1,
                p.JOINT_FIXED,
                [0, 0, 0],
                [0, 0, 0],
                t.tolist(),
                childFrameOrientation=q,
                physicsClientId=self.cid,
            )
        p.changeConstraint(self.constraint, t.tolist(), q, maxForce=300, physicsClientId=self.cid)

    def drive_fingers(self, width: float, force: float = 40.0) -> None:
        """Position-control both fingers towards an opening of ``width`` m."""
        for j in (0, 1):
            p.setJointMotorControl2(
                self.body,
                j,
                p.POSITION_CONTROL,
                targetPosition=width / 2,
                force=force,
                maxVelocity=0.1,
                physicsClientId=self.cid,
            )

    def width(self) -> float:
        """Current opening in metres."""
        return sum(p.getJointState(self.body, j, physicsClientId=self.cid)[0] for j in (0, 1))


def grasp_and_lift(
    cid: int,
    hand: FrankaHand,
    R: np.ndarray,
    t: np.ndarray,
    pregrasp_width: float,
    candidates: list[int],
    lift: float = 0.1,
) -> int | None:
    """Open to ``pregrasp_width`` m at the hand pose (R, t), close, lift by ``lift`` m (dynamic hand).

    Returns the body among ``candidates`` that rose by at least half the lift while touching both fingers
    (the one held), or None.
    """
    hand.set_pose(R, t, pregrasp_width)
    hand.hold(R, t)
    hand.drive_fingers(pregrasp_width)
    z0 = {b: p.getBasePositionAndOrientation(b, physicsClientId=cid)[0][2] for b in candidates}
    hand.drive_fingers(0.0)
    for _ in range(120):
        p.stepSimulation(physicsClientId=cid)
    steps = 120
    for i in range(1, steps + 1):
        hand.hold(R, t + np.array([0, 0, lift * i / steps]))
        p.stepSimulation(physicsClientId=cid)
    for _ in range(60):
        p.stepSimulation(physicsClientId=cid)
    for b in candidates:
        z1 = p.getBasePositionAndOrientation(b, physicsClientId=cid)[0][2]
        touching = {pt[3] for pt in p.getContactPoints(hand.body, b, physicsClientId=cid)}
        if z1 - z0[b] > 0.5 * lift and {0, 1} <= touching:
            return b
    return None


def execute_grasp(
    cid: int,
    hand: FrankaHand,
    target: int,
    contact: np.ndarray,
    baseline: np.ndarray,
    approach: np.ndarray,
    width: float,
    pregrasp_width: float,
    lift: float = 0.1,
) -> bool:
    """Trial one grasp of ``target`` with a dynamic hand (:func:`grasp_and_lift`): True when it is held."""
    R, t = hand_pose(contact, baseline, approach, width)
    return grasp_and_lift(cid, hand, R, t, pregrasp_width, [target], lift) == target
