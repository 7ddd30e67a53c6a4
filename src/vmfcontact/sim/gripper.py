"""A free-floating parallel-jaw hand (a :class:`vmfcontact.gripper.Gripper`) for collision checks and grasp
trials: the Franka hand's pybullet_data ``franka_panda`` meshes, or any gripper's boxes.

Hand frame: z = approach, y = finger opening direction (left finger moves along +y), x = y cross z; the
finger joints sit at z = ``gripper.finger_joint_z`` and each finger's inner face is at |y| = q (joint
position), so the opening is 2q, at most ``gripper.max_width``. The finger-pad centre line is
``gripper.depth`` along z (for the Franka hand: 0.0584, 0.08 and 0.1034 m).

A contact grasp ``(c, b, a, w)`` (contact, unit baseline towards the other contact, unit approach, width)
places the hand at ``t = c + (w/2) b - depth a`` with rotation columns ``[b x a, b, a]``
(:func:`vmfcontact.grasp.hand_pose`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..grasp import hand_pose, hand_pose_from_grasp_pose
from ..gripper import FRANKA, Gripper, GripperError
from .bullet import p

__all__ = [
    "SimHand",
    "grasp_and_lift",
    "execute_grasp",
    "hand_pose",
    "hand_pose_from_grasp_pose",
    "mesh_path",
]


def mesh_path(name: str) -> Path:
    """A gripper mesh file: ``name`` itself when absolute, else relative to ``pybullet_data``."""
    path = Path(name)
    if not path.is_absolute():
        import pybullet_data

        path = Path(pybullet_data.getDataPath()) / path
    if not path.is_file():
        raise GripperError(f"gripper mesh {name}: no such file ({path})")
    return path


def _flip() -> list[float]:
    return list(p.getQuaternionFromEuler([0, 0, np.pi]))


class SimHand:
    """The hand as a pybullet multibody (base = palm, two prismatic finger links) in a given client.

    ``gripper``: its dimensions, collision meshes or boxes, closing force and speed (default: Franka).
    ``visual``: give the hand visual shapes (its collision geometry, grey) so that renders show it.
    """

    def __init__(
        self, cid: int, dynamic: bool = False, visual: bool = False, gripper: Gripper = FRANKA
    ) -> None:
        self.cid, self.gripper = cid, gripper
        g = gripper
        if g.palm_mesh is not None:
            palm_kw = {"shapeType": p.GEOM_MESH, "fileName": str(mesh_path(g.palm_mesh))}
            finger_kw = {"shapeType": p.GEOM_MESH, "fileName": str(mesh_path(g.finger_mesh))}
            palm_at, finger_at = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
        else:  # boxes in the hand frame (x = -y of the gripper frame, y = its x)
            palm_kw = {
                "shapeType": p.GEOM_BOX,
                "halfExtents": [g.palm_half_y, g.palm_half_x, (g.palm_z[1] - g.palm_z[0]) / 2],
            }
            length = g.finger_z[1] - g.finger_z[0]
            finger_kw = {
                "shapeType": p.GEOM_BOX,
                "halfExtents": [g.finger_half_width, g.finger_thickness / 2, length / 2],
            }
            palm_at = [0.0, 0.0, sum(g.palm_z) / 2]
            finger_at = [0.0, g.finger_thickness / 2, (g.finger_z[0] + g.finger_z[1]) / 2 - g.finger_joint_z]

        def collision(kw: dict, at: list[float], flip: bool = False) -> int:
            return p.createCollisionShape(
                **kw,
                collisionFramePosition=at,
                collisionFrameOrientation=_flip() if flip else [0, 0, 0, 1],
                physicsClientId=cid,
            )

        def visual_shape(kw: dict, at: list[float], flip: bool = False) -> int:
            return p.createVisualShape(
                **kw,
                rgbaColor=[0.55, 0.55, 0.6, 1.0],
                visualFramePosition=at,
                visualFrameOrientation=_flip() if flip else [0, 0, 0, 1],
                physicsClientId=cid,
            )

        # the -y finger is the +y one turned by 180 degrees about z (about its joint frame's origin)
        mirrored = [-finger_at[0], -finger_at[1], finger_at[2]]  # the offset turns with it
        parts = ((palm_kw, palm_at, False), (finger_kw, finger_at, False), (finger_kw, mirrored, True))
        shapes = [collision(kw, at, flip) for kw, at, flip in parts]
        vis = [visual_shape(kw, at, flip) for kw, at, flip in parts] if visual else [-1, -1, -1]
        self.body = p.createMultiBody(
            baseMass=g.palm_mass if dynamic else 0.0,
            baseCollisionShapeIndex=shapes[0],
            baseVisualShapeIndex=vis[0],
            basePosition=[0, 0, 10],
            linkMasses=[g.finger_mass, g.finger_mass],
            linkCollisionShapeIndices=shapes[1:],
            linkVisualShapeIndices=vis[1:],
            linkPositions=[[0, 0, g.finger_joint_z], [0, 0, g.finger_joint_z]],
            linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0.01, 0.02], [0, -0.01, 0.02]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0],
            linkJointTypes=[p.JOINT_PRISMATIC, p.JOINT_PRISMATIC],
            linkJointAxis=[[0, 1, 0], [0, -1, 0]],
            physicsClientId=cid,
        )
        for j in (-1, 0, 1):
            p.changeDynamics(
                self.body, j, lateralFriction=g.friction, spinningFriction=0.1, physicsClientId=cid
            )
        for j in (0, 1):
            p.changeDynamics(
                self.body, j, jointLowerLimit=0.0, jointUpperLimit=g.max_width / 2, physicsClientId=cid
            )
        self.constraint: int | None = None

    def set_pose(self, R: np.ndarray, t: np.ndarray, width: float) -> None:
        """Teleport the hand to rotation R, position t (m) with the fingers opened to ``width`` m."""
        q = Rotation.from_matrix(R).as_quat()
        p.resetBasePositionAndOrientation(self.body, t.tolist(), q.tolist(), physicsClientId=self.cid)
        for j in (0, 1):
            p.resetJointState(self.body, j, min(width, self.gripper.max_width) / 2, physicsClientId=self.cid)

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

    def drive_fingers(self, width: float) -> None:
        """Position-control both fingers towards an opening of ``width`` m (the gripper's force and speed)."""
        for j in (0, 1):
            p.setJointMotorControl2(
                self.body,
                j,
                p.POSITION_CONTROL,
                targetPosition=width / 2,
                force=self.gripper.finger_force,
                maxVelocity=self.gripper.finger_speed,
                physicsClientId=self.cid,
            )

    def width(self) -> float:
        """Current opening in metres."""
        return sum(p.getJointState(self.body, j, physicsClientId=self.cid)[0] for j in (0, 1))


def grasp_and_lift(
    cid: int,
    hand: SimHand,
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
    hand: SimHand,
    target: int,
    contact: np.ndarray,
    baseline: np.ndarray,
    approach: np.ndarray,
    width: float,
    pregrasp_width: float,
    lift: float = 0.1,
) -> bool:
    """Trial one grasp of ``target`` with a dynamic hand (:func:`grasp_and_lift`): True when it is held."""
    R, t = hand_pose(contact, baseline, approach, width, hand.gripper.depth)
    return grasp_and_lift(cid, hand, R, t, pregrasp_width, [target], lift) == target
