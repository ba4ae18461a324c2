"""What holds the object and what it touches: attachment and contact queries.

The object is held either by the robot's gripper (rigidly at the flange, through the grasp
of :func:`~taskverify.world.gripper.gripper_geometry`) or by the hand proxy of
demonstrations, which follows it and is shown or hidden. Scenes are kinematic: poses are
set, never simulated, and contact is a closest-point query between the moving bodies
(the object with its gripper or visible hand) and the target or the table top;
penetration deeper than :data:`PENETRATION` counts, so ground truth is exact.
"""

from __future__ import annotations

from taskverify.types import Pose3D
from taskverify.world.scene import SceneBodies

PENETRATION = -2e-4  # closest-point distance below which two bodies interpenetrate, metres
HIDDEN = [0.0, 0.0, -5.0]  # where a hidden hand waits, below the floor, metres


class Contact:
    """Attachment of the held object to its holder, and its contact with the scene.

    Parameters
    ----------
    client : pybullet_utils.bullet_client.BulletClient
        The connected simulation.
    scene : SceneBodies
        Whose loaded instance's bodies are moved and queried.
    robot : bool
        The robot's gripper holds the object (else the hand proxy does).

    Attributes
    ----------
    hand_visible : bool
        The hand proxy is shown with the object (hand mode) and then counts as a mover.
    """

    def __init__(self, client, scene: SceneBodies, robot: bool):
        self.client = client
        self.scene = scene
        self.robot = robot
        self.hand_visible = False

    def place_by_hand(self, pose: Pose3D) -> None:
        """Put the object at ``pose`` (world, its part frame) with the hand holding it when
        the hand is visible (else the hand waits out of sight); no contact check."""
        b = self.scene.require()
        pos, q = pose.position.tolist(), pose.quaternion.tolist()
        self.client.resetBasePositionAndOrientation(b.object_body, pos, q)
        hand_pos = pos if self.hand_visible else HIDDEN
        self.client.resetBasePositionAndOrientation(b.hand_body, hand_pos, q)

    def sync_attached(self, tool: Pose3D) -> None:
        """Move the object and the gripper to the robot's tool pose ``tool`` (world, the
        object's part frame) and hide the hand (robot mode)."""
        b = self.scene.require()
        pos, q = tool.position.tolist(), tool.quaternion.tolist()
        self.client.resetBasePositionAndOrientation(b.object_body, pos, q)
        if b.gripper_body is not None:
            self.client.resetBasePositionAndOrientation(b.gripper_body, pos, q)
        self.client.resetBasePositionAndOrientation(b.hand_body, HIDDEN, q)

    def movers(self) -> list[int]:
        """The bodies that move with the object: it and its gripper, or its visible hand."""
        b = self.scene.require()
        out = [b.object_body]
        if self.robot and b.gripper_body is not None:
            out.append(b.gripper_body)
        elif self.hand_visible:
            out.append(b.hand_body)
        return out

    def min_distance(self, margin: float = 0.01) -> float:
        """Smallest closest-point distance between the movers and the target or the table,
        metres (``margin`` if all are farther)."""
        b = self.scene.require()
        best = margin
        for a in self.movers():
            for other in (b.target_body, self.scene.table):
                for pt in self.client.getClosestPoints(a, other, margin):
                    best = min(best, pt[8])
        return float(best)

    def in_contact(self) -> bool:
        """True when a mover interpenetrates the target or the table."""
        return self.min_distance(0.0) < PENETRATION
