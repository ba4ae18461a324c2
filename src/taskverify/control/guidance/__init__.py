"""The guidance loop, composed of parts (the paper's II-B, III-C).

:class:`GuidanceController` (``loop``) runs observe -> estimate the status -> decide ->
move, calling parts it is given or builds from the settings:

* :class:`ClaimGate` (``claims``): when a success claim is believed;
* :class:`GoalFusion` (``goal``): the goal tool pose, the cameras' fused with the prior's;
* :class:`Planner` (``plan``): the ProMP conditioned on the accepted observations, the
  phase, the jump gate;
* :class:`TargetLocator` (``target``): where the target is when the arm knows where the
  held object is (the detector's target boxes over the trial, the camera check);
* :class:`TouchSearch` (``search``): the attempts at the goal after the plan's end;
* :class:`StepRecorder` (``records``): the step records and the trial's result.

A trial's state is one :class:`TrialState` (``state``), handed to every part; the parts keep
only their settings. :class:`Arm` (``arm``) is the safety-wrapped robot with the held
object's centre in its tool frame.
"""

from taskverify.control.guidance.arm import Arm, clip_step
from taskverify.control.guidance.claims import Claim, ClaimGate
from taskverify.control.guidance.goal import (
    GoalFusion,
    fuse_goal,
    nearest_symmetric,
    symmetric_turns,
)
from taskverify.control.guidance.loop import (
    OBJECT_SOURCES,
    GuidanceController,
    check_guide_config,
)
from taskverify.control.guidance.plan import Planner
from taskverify.control.guidance.records import (
    PLAN_PHASES,
    GuidanceResult,
    StepRecord,
    StepRecorder,
)
from taskverify.control.guidance.search import (
    SEARCH_JAM_M,
    SEARCH_WIGGLE_M,
    TouchSearch,
    search_offsets,
)
from taskverify.control.guidance.state import TrialState
from taskverify.control.guidance.target import TargetLocator, best_target_centre, relative_of

__all__ = [
    "OBJECT_SOURCES",
    "PLAN_PHASES",
    "SEARCH_JAM_M",
    "SEARCH_WIGGLE_M",
    "Arm",
    "Claim",
    "ClaimGate",
    "GoalFusion",
    "GuidanceController",
    "GuidanceResult",
    "Planner",
    "StepRecord",
    "StepRecorder",
    "TargetLocator",
    "TouchSearch",
    "TrialState",
    "best_target_centre",
    "check_guide_config",
    "clip_step",
    "fuse_goal",
    "nearest_symmetric",
    "relative_of",
    "search_offsets",
    "symmetric_turns",
]
