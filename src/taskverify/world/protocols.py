"""The ``World`` and ``Robot`` protocols: what the recorder and the guidance loop use.

The PyBullet simulation (:class:`taskverify.world.sim.PyBulletWorld`) is one
implementation; a user's calibrated cameras and arm are another. Nothing here imports the
simulator.

A world owns calibrated cameras and renders (or grabs) one RGB frame per camera; where it
knows the ground truth (the simulator) it also reports it and whether the task has
succeeded. A robot moves its tool, which is the held object's part frame (the object is
rigidly attached to the end effector), and may be stopped by contact.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from taskverify.geometry.camera import PinholeCamera
from taskverify.types import Pose3D


@dataclass(frozen=True)
class MoveResult:
    """Outcome of :meth:`Robot.move_to`.

    Attributes
    ----------
    reached : bool
        The tool reached the commanded pose (within the robot's accuracy).
    stopped_by_contact : bool
        Motion stopped because the next increment would have pushed the held object into
        something (a jammed peg).
    pose : Pose3D
        The tool pose actually reached.
    reason : str
        ``"reached"``, ``"contact"`` or ``"unreachable"`` (inverse kinematics or joint
        limits).
    steps : int
        Increments executed.
    """

    reached: bool
    stopped_by_contact: bool
    pose: Pose3D
    reason: str = "reached"
    steps: int = 0


@runtime_checkable
class Robot(Protocol):
    """An arm holding the task's object; its tool frame is the object's part frame."""

    def end_effector_pose(self) -> Pose3D:
        """The tool (held object's part frame) pose in the world."""
        ...

    def move_to(self, pose: Pose3D) -> MoveResult:
        """Move the tool to ``pose`` in small increments; contact stops the motion."""
        ...

    def joint_positions(self) -> np.ndarray:
        """Current joint angles, radians, shape (n_joints,)."""
        ...

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint limits, radians, each of shape (n_joints,)."""
        ...


@runtime_checkable
class World(Protocol):
    """Calibrated cameras looking at a task scene, optionally with a robot in it.

    Use as a context manager (``with world: ...``); :meth:`close` releases the cameras or
    the simulator.
    """

    @property
    def cameras(self) -> dict[str, PinholeCamera]:
        """Camera name -> the *nominal* calibration (what a calibration procedure gave)."""
        ...

    @property
    def robot(self) -> Robot | None:
        """The arm, or None (demonstrations by a person)."""
        ...

    def reset(self, instance: str, *, seed: int = 0) -> None:
        """Set up a scene of task instance ``instance``."""
        ...

    def render(self) -> dict[str, np.ndarray]:
        """One frame per camera: name -> (H, W, 3) uint8 RGB."""
        ...

    def ground_truth(self) -> dict[str, Any] | None:
        """The frame's ``truth`` dict (see :mod:`taskverify.dataset.episode`), or None."""
        ...

    def is_success(self) -> bool | None:
        """Whether the task is geometrically done now, or None when unknown."""
        ...

    def close(self) -> None: ...

    def __enter__(self) -> World: ...

    def __exit__(self, exc_type, exc, tb) -> None: ...
