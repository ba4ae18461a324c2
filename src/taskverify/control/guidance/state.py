"""The state of one guidance trial, in one place, handed to every part of the loop.

:class:`TrialState` holds what a trial learns and decides as it goes (the phase, the
accepted observations, the plan conditioned on them, the goal samples, the search's
progress, the records); the parts (:mod:`.claims`, :mod:`.goal`, :mod:`.plan`,
:mod:`.target`, :mod:`.search`, :mod:`.records`) keep only their settings, so one
controller runs any number of trials and a part can be tested on a state made by hand.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.geometry.target_memory import TargetMemory
from taskverify.motion import ProMP
from taskverify.types import Pose3D


@dataclass
class TrialState:
    """What one trial of the loop knows and has decided so far.

    Attributes
    ----------
    promp : ProMP
        The task's ProMP of the object's centre relative to the target's (3-D, metres),
        unconditioned.
    r_goal : array (3,), metres
        The learned goal: the ProMP's mean relative position at k = 1.
    seen : ProMP
        ``promp`` conditioned on every accepted observation (shifted by ``offset``).
    goal_samples : deque of arrays (3,), metres
        The visual estimates of the goal tool position, the last ``goal_window`` of them.
    observed : list of (phase, array (3,))
        The accepted observations, unshifted.
    rel : array (3,) or None
        The last accepted relative position, metres; None before the first.
    tool_at_rel : Pose3D or None
        The tool pose when ``rel`` was seen.
    offset : array (3,), metres
        Added to the observations for planning (:meth:`.goal.GoalFusion.set_offset`).
    k : float
        The phase on the plan, in [0, 1].
    step : int
        Control steps so far (commands and holds).
    rejections, blind, confirmations : int
        Jumps in a row; observations in a row without a usable relative position; believed
        success claims in a row.
    fresh, verified : bool
        A new observation was accepted since the last move; success is verified.
    end_attempts : int
        Attempts at the goal after the plan's end.
    surface_z : float or None
        Height where an end descent touched, metres.
    search_points : array (n, 2) or None
        The search's probes (x, y), metres, in order, once the search has begun.
    search_next : int
        The next probe (times the turns) of the search.
    search_over : bool
        The search is done (or off: ``search_radius_m <= 0``).
    entered : int
        Set when a probe went in and its success is not verified yet.
    probes : int
        Probes of the last search step, not yet in a record.
    check : CameraCheck or None
        The camera check (``object_source = "robot"`` with cameras).
    registered : bool
        The first view was registered against the reference views.
    target_boxes : TargetMemory
        The detector's target-box centres per camera, pixels (``target_point = "box"``).
    goal_estimate : array (3,) or None
        The goal tool position the loop last believed in, metres.
    start_rotation : Rotation or None
        The tool's orientation at the start.
    goal_rotation : Rotation or None
        The goal orientation, once chosen (:meth:`.goal.GoalFusion.rotation`).
    last_command : list of 3 floats or None
        The step's last commanded tool position, metres.
    records : list of StepRecord
    t0, step_t0 : float
        ``time.perf_counter()`` at the trial's and at the step's start.
    """

    promp: ProMP
    r_goal: np.ndarray
    seen: ProMP
    goal_samples: deque
    search_over: bool
    check: Any = None
    observed: list[tuple[float, np.ndarray]] = field(default_factory=list)
    rel: np.ndarray | None = None
    tool_at_rel: Pose3D | None = None
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    k: float = 0.0
    step: int = 0
    rejections: int = 0
    blind: int = 0
    confirmations: int = 0
    fresh: bool = False
    verified: bool = False
    end_attempts: int = 0
    surface_z: float | None = None
    search_points: np.ndarray | None = None
    search_next: int = 0
    entered: int = 0
    probes: int = 0
    registered: bool = False
    target_boxes: TargetMemory = field(default_factory=TargetMemory)
    goal_estimate: np.ndarray | None = None
    start_rotation: Rotation | None = None
    goal_rotation: Rotation | None = None
    last_command: list[float] | None = None
    records: list = field(default_factory=list)
    t0: float = 0.0
    step_t0: float = 0.0

    @classmethod
    def start(
        cls, promp: ProMP, goal_window: int, search_radius_m: float, check: Any = None
    ) -> TrialState:
        """A new trial's state: nothing seen, the clocks started now.

        Parameters
        ----------
        promp : ProMP
            The task's ProMP (3-D, fitted).
        goal_window : int
            How many visual goal samples are kept (at least 1).
        search_radius_m : float
            The search by touch's radius; 0 or less: no search.
        check : CameraCheck, optional
        """
        now = time.perf_counter()
        return cls(
            promp=promp,
            r_goal=promp.mean(1.0)[0],
            seen=promp,
            goal_samples=deque(maxlen=max(1, goal_window)),
            search_over=search_radius_m <= 0,
            check=check,
            t0=now,
            step_t0=now,
        )

    def begin_step(self, count: bool = True) -> None:
        """Start a control step: count it (unless ``count`` is False: the first look),
        restart the step's clock, forget the last command."""
        self.step += int(count)
        self.step_t0 = time.perf_counter()
        self.last_command = None
