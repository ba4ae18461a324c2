"""The guidance loop's parts (control/guidance/): each on a trial state made by hand, and the
loop calling the parts it is given in place of its defaults."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from taskverify.config import GuideConfig
from taskverify.control import GuidanceController, SafeRobot
from taskverify.control.guidance import (
    Arm,
    ClaimGate,
    GoalFusion,
    Planner,
    StepRecorder,
    TargetLocator,
    TouchSearch,
    TrialState,
)
from taskverify.types import Detection, Pose3D, Status, TaskStatus

from .fakes import (
    CENTRE_IN_TOOL,
    GOAL_REL,
    TARGET,
    PointRobot,
    ScriptedEstimator,
    fake_promp,
    goal_tool_pose,
    start_pose,
)

PROMP = fake_promp()
CFG = GuideConfig()
FLOOR = (TARGET + GOAL_REL)[2] - 0.002


def _state(**changes) -> TrialState:
    state = TrialState.start(PROMP, CFG.goal_window, CFG.search_radius_m)
    return dataclasses.replace(state, **changes)


def _arm(pose: Pose3D | None = None) -> Arm:
    return Arm(SafeRobot(PointRobot(pose or goal_tool_pose())), CENTRE_IN_TOOL)


def test_a_new_state_has_seen_nothing():
    state = _state()
    assert state.seen is PROMP and state.rel is None and state.k == 0.0 and state.step == 0
    np.testing.assert_allclose(state.r_goal, PROMP.mean(1.0)[0])
    assert state.goal_samples.maxlen == CFG.goal_window and not state.search_over
    assert TrialState.start(PROMP, 0, 0.0).search_over  # no radius: no search
    state.begin_step(count=False)
    assert state.step == 0
    state.last_command = [1.0, 2.0, 3.0]
    state.begin_step()
    assert state.step == 1 and state.last_command is None


def test_the_goal_is_fused_per_axis_and_a_far_visual_goal_is_set_aside():
    arm, g = _arm(), goal_tool_pose()
    fusion = GoalFusion(CFG, g)
    state = _state()
    state.goal_samples.append(g.position + np.array([0.002, 0.0, 0.004]))
    pos = fusion.pose(state, arm).position
    assert 0.0 < pos[0] - g.position[0] < 0.002  # the cameras decide across the table ...
    assert abs(pos[2] - g.position[2]) < 0.001  # ... the prior decides the height
    np.testing.assert_array_equal(state.goal_estimate, pos)
    np.testing.assert_array_equal(state.offset, np.zeros(3))
    # 5 cm off across: the cameras are off, not the prior; the plan is shifted by as much
    state = _state()
    state.goal_samples.append(g.position + np.array([0.05, 0.0, 0.0]))
    np.testing.assert_allclose(fusion.pose(state, arm).position, g.position)
    np.testing.assert_allclose(state.offset, [0.05, 0.0, 0.0])
    # without samples the believed goal is the prior's; without a prior either, none
    assert np.allclose(fusion.believed(_state(), arm), g.position)
    assert GoalFusion(CFG).believed(_state(), arm) is None


def test_a_claim_is_believed_only_late_and_near_the_goal():
    arm, g = _arm(), goal_tool_pose()
    gate = ClaimGate(CFG)
    claim = TaskStatus(Status.SUCCESS, 0.9, "fake")
    state = _state()  # k = 0: too early
    c = gate.judge(state, claim, arm, lambda: g.position)
    assert (c.claimed, c.early, c.ok, state.verified) == (True, True, False, False)
    state = _state(k=1.0)
    c = gate.judge(state, claim, arm, lambda: g.position)
    assert c.ok and state.verified and state.confirmations == 1
    far = g.position + np.array([0.2, 0.0, 0.0])  # the arm believes the goal is 20 cm away
    assert gate.judge(_state(k=1.0), claim, arm, lambda: far).early
    # a probe went in: believed wherever the goal estimate is
    assert gate.judge(_state(k=1.0, entered=1), claim, arm, lambda: far).ok
    progress = gate.judge(state, TaskStatus(Status.IN_PROGRESS, 0.5, "fake"), arm, lambda: far)
    assert not progress.claimed and state.confirmations == 0 and not state.verified


def test_the_planner_accepts_gates_jumps_and_forgets():
    arm = _arm()
    planner = Planner(CFG)
    state = _state()
    rel = np.array([0.0, 0.0, 0.1])
    planner.accept(state, rel, 0.0, arm.pose())
    assert state.rel is rel and len(state.observed) == 1 and state.seen is not PROMP
    assert not planner.jumped(state, rel + 0.5 * CFG.jump_gate_m, arm)
    assert planner.jumped(state, rel + 2.0 * CFG.jump_gate_m, arm)
    state.goal_samples.append(np.zeros(3))
    planner.forget(state)
    assert state.seen is PROMP and not state.observed and not state.goal_samples


def test_the_target_box_centres_are_remembered_over_the_trial():
    cams = {"base": object(), "side": object()}
    locator = TargetLocator(dataclasses.replace(CFG, object_source="robot"), cams)
    state = _state()
    regressed = {"base": SimpleNamespace(x=1.0, y=1.0), "side": SimpleNamespace(x=7.0, y=8.0)}
    for u in (10.0, 30.0, 14.0):
        dets = {"base": [Detection("fake", "target", [u - 2, 0.0, u + 2, 4.0], 0.9)]}
        status = TaskStatus(Status.IN_PROGRESS, 0.5, "fake", detections=dets)
        out = locator.box_centres(state, status, regressed)
    assert (out["base"].x, out["base"].y) == (14.0, 2.0)  # the median of 10, 30, 14
    assert out["side"] is regressed["side"]  # never boxed: the regression stands


def test_the_loop_calls_the_parts_it_is_given():
    calls = []

    class Recorder(StepRecorder):
        def step(self, state, action, *args):
            calls.append(action)
            super().step(state, action, *args)

    class NeverBelieved(ClaimGate):
        def judge(self, state, status, arm, goal):
            c = super().judge(state, status, arm, goal)
            state.confirmations, state.verified = 0, False
            return dataclasses.replace(c, early=c.claimed, ok=False)

    rng = np.random.default_rng(0)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    cfg = dataclasses.replace(CFG, max_steps=25)
    ctl = GuidanceController(
        robot, ScriptedEstimator(robot), PROMP, dict, "fake", cfg=cfg,
        goal_prior=goal_tool_pose(), centre_in_tool=CENTRE_IN_TOOL, rng=0,
        claims=NeverBelieved(cfg), recorder=Recorder(), search=TouchSearch(cfg, rng=0),
    )  # fmt: skip
    result = ctl.run()
    assert result.status == Status.FAILURE and result.steps == 25  # no claim is believed
    claims = [r.observation for r in result.records if r.status == "success"]
    assert claims and "success" not in claims  # claims made, none believed
    assert calls == [r.action for r in result.records] and calls[0] == "observe"
    assert ctl.state.records is result.records


@pytest.mark.parametrize("seed", range(2))
def test_each_run_starts_a_new_trial_state(seed):
    rng = np.random.default_rng(seed)
    start = start_pose(rng)
    robot = PointRobot(start, floor_z=FLOOR)
    ctl = GuidanceController(
        robot, ScriptedEstimator(robot), PROMP, dict, "fake", goal_prior=goal_tool_pose(),
        centre_in_tool=CENTRE_IN_TOOL, rng=seed,
    )  # fmt: skip
    assert ctl.state is None
    first = ctl.run()
    state = ctl.state
    robot.pose = start  # the same start again
    second = ctl.run()
    assert ctl.state is not state and first.status == second.status == Status.SUCCESS
    strip = [dataclasses.replace(r, seconds=0.0) for r in first.records]
    assert strip == [dataclasses.replace(r, seconds=0.0) for r in second.records]
