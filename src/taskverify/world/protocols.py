"""The ``World``, ``Robot`` and ``Estimator`` protocols: what the recorder and the guidance
loop use.

The PyBullet simulation (:class:`taskverify.world.sim.PyBulletWorld`) is one
implementation; a user's calibrated cameras and arm are another. Nothing here imports the
simulator.

A world owns calibrated cameras and renders (or grabs) one RGB frame per camera; where it
knows the ground truth (the simulator) it also reports it and whether the task has
succeeded. A robot moves its tool, which is the held object's part frame (the object is
rigidly attached to the end effector), may be stopped by contact, and previews its inverse
kinematics without moving (what the safety layer checks before a command runs). An
estimator turns one frame per camera into a :class:`~taskverify.types.TaskStatus`
(:class:`taskverify.status.TaskStatusEstimator` is the trained one): the guidance loop asks
nothing else of it.

The protocols are ``runtime_checkable``: ``isinstance(obj, Robot)`` says whether ``obj``
has every method (not whether their signatures match); :func:`missing_members` names the
ones it lacks, for an error message.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from taskverify.geometry.camera import PinholeCamera
from taskverify.types import Pose3D, TaskStatus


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

    def preview_ik(self, pose: Pose3D) -> np.ndarray | None:
        """Solve inverse kinematics for the tool at ``pose`` without moving the arm.

        The safety layer (:class:`~taskverify.control.safety.SafeRobot`) checks the
        solution against :meth:`joint_limits` before it lets a command run, so the solver
        should be the one :meth:`move_to` uses, started from the current joints.

        Returns
        -------
        array, shape (n_joints,), radians, or None
            The joint angles that put the tool at ``pose``; None when the pose is
            unreachable (no solution within the solver's tolerance).
        """
        ...


@runtime_checkable
class Estimator(Protocol):
    """What the guidance loop asks of a task status estimator: the status of one scene.

    :class:`taskverify.status.TaskStatusEstimator` (the trained model) and
    :class:`taskverify.control.oracle.OracleEstimator` (the simulator's ground truth)
    implement it; so can a user's own estimator.
    """

    def assess(self, frames: Mapping[str, np.ndarray], task: str | None = None) -> TaskStatus:
        """The status of the scene seen in ``frames``.

        Parameters
        ----------
        frames : mapping camera name -> array (H, W, 3) uint8 RGB
            One frame per camera.
        task : str, optional
            The task to assess.

        Returns
        -------
        TaskStatus
            Always a :class:`~taskverify.types.TaskStatus` (its constructor validates the
            numbers); the loop reads its fields by name and refuses anything else.
        """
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


def missing_members(obj: Any, protocol: type) -> list[str]:
    """The public members of ``protocol`` that ``obj`` lacks: absent, or a method set to
    None (as ``isinstance`` with a ``runtime_checkable`` protocol judges them).

    Parameters
    ----------
    obj : object
    protocol : a Protocol class of this module

    Returns
    -------
    list of str
        In the protocol's order; empty when ``isinstance(obj, protocol)`` holds.
    """
    missing = []
    for name, member in vars(protocol).items():
        if name.startswith("_"):
            continue
        if not hasattr(obj, name) or (callable(member) and getattr(obj, name) is None):
            missing.append(name)
    return missing
