"""The guidance loop with fake robots and estimators: it finishes, it fails after N steps, and
no estimator output (NaN, unknown, wild jumps) ever gets a command past the safety limits."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from taskverify.config import GuideConfig
from taskverify.control import GuidanceController, SafetyLimits, clip_step, fuse_goal
from taskverify.control.guidance import (
    nearest_symmetric,
    relative_of,
    search_offsets,
    symmetric_turns,
)
from taskverify.types import Pose3D, Status, TaskStatus

from .fakes import (
    CENTRE_IN_TOOL,
    GOAL_REL,
    TARGET,
    HoleRobot,
    PointRobot,
    ScriptedEstimator,
    centre_of,
    fake_promp,
    goal_tool_pose,
    is_done,
    start_pose,
    true_relative,
)

FLOOR = (TARGET + GOAL_REL)[2] - 0.002
PROMP = fake_promp()
CFG = GuideConfig()
LIMITS = SafetyLimits.from_config(CFG)


def _controller(robot, est, prior=None, cfg=CFG, seed=0):
    return GuidanceController(
        robot,
        est,
        PROMP,
        dict,
        "fake",
        cfg=cfg,
        goal_prior=prior,
        centre_in_tool=CENTRE_IN_TOOL,
        rng=seed,
    )


def _claim(status, rel) -> TaskStatus:
    """A success claim with ``status``'s target position and the relative position ``rel``."""
    return TaskStatus(
        Status.SUCCESS, 0.9, "fake", relative_position=rel, target_position=status.target_position
    )


def _prior(rng, sigma=0.006) -> Pose3D:
    g = goal_tool_pose()
    return Pose3D(g.position + rng.normal(0.0, sigma, 3) * [1.0, 1.0, 0.3], g.quaternion)


# ------------------------------------------------------------------------------ maths
def test_clip_step_limits_translation_and_rotation_together():
    a = Pose3D(np.zeros(3))
    b = Pose3D(np.array([0.1, 0.0, 0.0]), Rotation.from_euler("z", 0.2).as_quat())
    c = clip_step(a, b, 0.05, 1.0)
    np.testing.assert_allclose(c.position, [0.05, 0, 0], atol=1e-12)
    assert Rotation.from_quat(c.quaternion).magnitude() == pytest.approx(0.1)
    c = clip_step(a, b, 1.0, 0.05)
    np.testing.assert_allclose(c.position, [0.025, 0, 0], atol=1e-12)
    assert clip_step(a, b, 1.0, 1.0) is b


def test_fuse_goal_weighs_each_axis_by_its_variance():
    prior, visual = np.zeros(3), np.array([0.01, 0.01, 0.01])
    pc = np.diag([1e-4, 1e-6, 1e-5])
    vc = np.diag([1e-6, 1e-4, 1e-5])
    f = fuse_goal(prior, pc, visual, vc)
    assert f[0] == pytest.approx(0.01 * 100 / 101)  # the cameras win across
    assert f[1] == pytest.approx(0.01 / 101)  # the prior wins
    assert f[2] == pytest.approx(0.005)  # equal: halfway


def test_nearest_symmetric_turns_the_goal_by_its_symmetry_toward_the_current():
    goal = Rotation.from_euler("x", np.pi)  # tool z pointing down
    current = goal * Rotation.from_euler("z", 1.2)
    assert nearest_symmetric(goal, current, 1) is goal
    sq = nearest_symmetric(goal, current, 4)  # quarter turns: 1.2 -> pi/2 is nearest
    assert (sq.inv() * current).magnitude() == pytest.approx(np.pi / 2 - 1.2)
    round_ = nearest_symmetric(goal, current * Rotation.from_euler("x", 0.1), 0)
    assert (round_.inv() * current).magnitude() == pytest.approx(0.0, abs=1e-9)
    turns = symmetric_turns(goal, current, 4)
    gaps = [(r.inv() * current).magnitude() for r in turns]
    assert len(turns) == 4 and gaps == sorted(gaps) and turns[0].approx_equal(sq)
    assert len(symmetric_turns(goal, current, 0, n_round=12)) == 12
    # the equivalents keep the tool axis: only the turn about it changes
    for r in (*turns, round_):
        np.testing.assert_allclose(r.apply([0, 0, 1]), goal.apply([0, 0, 1]), atol=1e-12)


def test_relative_of_accepts_only_finite_in_progress_positions():
    ok = TaskStatus(Status.IN_PROGRESS, 0.5, "t", relative_position=[0.1, 0.2, 0.3])
    np.testing.assert_allclose(relative_of(ok), [0.1, 0.2, 0.3])
    assert relative_of(TaskStatus(Status.UNKNOWN, 0.0, "t")) is None
    assert relative_of(TaskStatus(Status.SUCCESS, 0.9, "t")) is None
    assert relative_of(TaskStatus(Status.IN_PROGRESS, 0.5, "t")) is None
    # NaN and wrong shapes cannot be in a status (test_adversarial.py); held and target can
    # the robot's own object centre against the cameras' target
    seen = TaskStatus(Status.IN_PROGRESS, 0.5, "t", relative_position=[9.0, 9.0, 9.0])
    assert relative_of(seen, held=[1.0, 1.0, 1.0]) is None  # no target position
    seen = TaskStatus(
        Status.IN_PROGRESS, 0.5, "t", relative_position=[9.0, 9.0, 9.0], target_position=[1, 2, 3]
    )
    np.testing.assert_allclose(relative_of(seen, held=[1.5, 2.0, 3.5]), [0.5, 0.0, 0.5])
    assert relative_of(seen, held=[np.nan, 0.0, 0.0]) is None
    # unknown because the held object was not seen: the arm knows where it holds it
    unseen = TaskStatus(Status.UNKNOWN, 0.0, "t", target_position=[1, 2, 3])
    np.testing.assert_allclose(relative_of(unseen, held=[1.5, 2.0, 3.5]), [0.5, 0.0, 0.5])
    assert relative_of(unseen) is None  # from the cameras alone it is unusable
    lost = TaskStatus(Status.UNKNOWN, 0.0, "t")  # no target: hold
    assert relative_of(lost, held=[1.5, 2.0, 3.5]) is None
    # the controller's own target, when given, replaces the status's; a non-finite one counts
    # as none
    np.testing.assert_allclose(
        relative_of(unseen, held=[1.5, 2.0, 3.5], target=[1.5, 2.0, 3.0]), [0.0, 0.0, 0.5]
    )
    assert relative_of(unseen, held=[1.5, 2.0, 3.5], target=[np.nan, 0.0, 0.0]) is None
    assert relative_of(unseen, held=[1.5, 2.0, 3.5], target=[1.0, 2.0]) is None


def test_the_robot_object_source_ignores_a_biased_object_estimate():
    """An estimator whose object is 8 mm off but whose target is right: with the arm's own
    object centre the loop finishes without searching; from the cameras' relative position it
    needs the search."""
    results = {}
    for source in ("robot", "vision"):
        rng = np.random.default_rng(11)
        robot = HoleRobot(start_pose(rng))

        class ObjectOff(ScriptedEstimator):
            def assess(self, frames, task=None):
                s = super().assess(frames, task)
                if s.relative_position is None:
                    return s
                return TaskStatus(
                    s.status,
                    s.confidence,
                    "fake",
                    relative_position=s.relative_position,
                    target_position=TARGET,
                )

        est = ObjectOff(robot, bias_m=(0.008, 0.0, 0.0))
        cfg = dataclasses.replace(CFG, object_source=source)
        res = _controller(robot, est, _prior(rng), cfg=cfg).run()
        results[source] = (res.status, is_done(robot), sum(r.probes for r in res.records))
    assert results["robot"] == (Status.SUCCESS, True, 0)
    assert results["vision"][:2] == (Status.SUCCESS, True) and results["vision"][2] > 0
    with pytest.raises(ValueError, match="object_source"):
        _controller(robot, est, cfg=dataclasses.replace(CFG, object_source="lidar"))


# ------------------------------------------------------------------------------ the loop
@pytest.mark.parametrize("seed", range(4))
def test_a_perfect_estimator_guides_the_fake_robot_to_success(seed):
    rng = np.random.default_rng(seed)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    est = ScriptedEstimator(robot)
    result = _controller(robot, est, _prior(rng), seed=seed).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    assert result.steps <= 15
    assert result.records[-1].status == "success"
    assert result.safety["refused"] == 0 and result.safety["checked"] == len(robot.commands)


def test_each_step_records_the_plan_through_its_observation():
    from taskverify.control.guidance import PLAN_PHASES

    rng = np.random.default_rng(0)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    result = _controller(robot, ScriptedEstimator(robot), _prior(rng)).run()
    used = [r for r in result.records if r.observation == "used"]
    assert len(used) >= 3 and all(r.plan is not None for r in used)
    for r in used:
        plan = np.asarray(r.plan)
        assert plan.shape == (len(PLAN_PHASES), 3)
        # conditioned on the observation with variance 1e-4 m^2: the plan passes within a
        # few centimetres of what was seen, at the phase it was seen
        at = np.array([np.interp(r.phase, PLAN_PHASES, plan[:, d]) for d in range(3)])
        assert np.linalg.norm(at - r.relative_position) < 0.03
    first, last = np.asarray(used[0].plan), np.asarray(used[-1].plan)
    assert not np.allclose(first, last)  # it was updated along the way


def test_without_a_prior_it_keeps_the_orientation_and_still_arrives():
    rng = np.random.default_rng(5)
    start = start_pose(rng)
    robot = PointRobot(start, floor_z=FLOOR)
    result = _controller(robot, ScriptedEstimator(robot, noise_m=0.0003, seed=5)).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    assert Rotation.from_quat(robot.pose.quaternion).approx_equal(
        Rotation.from_quat(start.quaternion), atol=1e-9
    )


def test_failure_is_declared_after_max_steps():
    rng = np.random.default_rng(1)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)

    class Biased(ScriptedEstimator):  # always sees the object 1 cm off: never done
        def assess(self, frames, task=None):
            off = np.array([0.01, 0.0, 0.0])
            rel = true_relative(self.robot) + off
            return TaskStatus(
                Status.IN_PROGRESS, 0.8, "fake", relative_position=rel, target_position=TARGET - off
            )

    cfg = GuideConfig(max_steps=17)
    result = _controller(robot, Biased(robot), _prior(rng), cfg=cfg).run()
    assert result.status == Status.FAILURE
    assert result.steps == 17
    assert [r.step for r in result.records] == list(range(18))
    assert {r.action for r in result.records[1:]} <= {"plan", "settle", "search", "random"}
    # the end: a search by touch (a floor everywhere: nothing goes in), then random motions
    assert [r.action for r in result.records].count("search") == 1
    assert "random" in {r.action for r in result.records}


def test_unknown_forever_holds_and_never_moves():
    rng = np.random.default_rng(2)
    robot = PointRobot(start_pose(rng))
    est = ScriptedEstimator(robot, kinds=("unknown",))
    cfg = GuideConfig(max_steps=12, max_holds=100)
    result = _controller(robot, est, _prior(rng), cfg=cfg).run()
    assert result.status == Status.FAILURE and result.steps == 12
    assert robot.commands == [] and result.safety["checked"] == 0
    assert est.calls == 13


def test_failure_is_declared_when_the_cameras_lose_the_task():
    rng = np.random.default_rng(2)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    # sees it for a while, then never again: 5 unusable observations in a row end the trial
    est = ScriptedEstimator(robot, kinds=["ok"] * 4 + ["unknown"] * 100)
    result = _controller(robot, est, _prior(rng), cfg=GuideConfig(max_holds=5)).run()
    assert result.status == Status.FAILURE
    assert [r.observation for r in result.records[-5:]] == ["unusable"] * 5
    assert est.calls == 4 + 5 and result.steps == 8


def test_nan_and_unknown_observations_are_followed_by_a_hold():
    rng = np.random.default_rng(3)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    est = ScriptedEstimator(robot, kinds=("ok", "nan", "ok", "unknown", "ok", "ok"))
    result = _controller(robot, est, _prior(rng)).run()
    assert result.status == Status.SUCCESS
    _assert_no_move_on_a_guess(result.records, est.given)


def test_open_loop_goes_to_the_prior_and_knows_nothing():
    rng = np.random.default_rng(4)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    prior = _prior(rng, sigma=0.01)
    est = ScriptedEstimator(robot)
    result = _controller(robot, est, prior).run_open_loop()
    assert result.status == Status.UNKNOWN and est.calls == 0
    # it ends where it believes the goal is (pressed down to the floor if it is lower)
    np.testing.assert_allclose(robot.pose.position[:2], prior.position[:2], atol=1e-9)
    assert not is_done(robot)  # 1 cm of calibration error misses the 1.5 mm tolerance
    with pytest.raises(ValueError, match="prior"):
        _controller(robot, est).run_open_loop()


# ------------------------------------------------------------------------------ search
def test_search_offsets_spiral_out_over_the_whole_disc():
    offs = search_offsets(0.012, 0.0015)
    r = np.linalg.norm(offs, axis=1)
    assert np.all(np.diff(np.round(r, 9)) >= 0) and r[0] == 0.0 and r.max() <= 0.012 + 1e-12
    assert abs(len(offs) - np.pi * (0.012 / 0.0015) ** 2) < 0.1 * len(offs)
    assert len(np.unique(np.round(offs / 0.0015), axis=0)) == len(offs)  # a grid, no repeats
    # every point of the disc is within half a diagonal of a probe
    rng = np.random.default_rng(0)
    a, rr = rng.uniform(-np.pi, np.pi, 2000), 0.011 * np.sqrt(rng.uniform(size=2000))
    pts = np.stack([rr * np.cos(a), rr * np.sin(a)], 1)
    nearest = np.min(np.linalg.norm(pts[:, None] - offs[None], axis=2), axis=1)
    assert nearest.max() <= 0.0015 * np.sqrt(0.5) + 1e-9
    np.testing.assert_array_equal(search_offsets(0.0, 0.0015), [[0.0, 0.0]])
    with pytest.raises(ValueError, match="search_pitch_m"):
        search_offsets(0.01, 0.0)


@pytest.mark.parametrize("bias", [(0.006, 0.0, 0.0), (-0.004, 0.007, 0.0)])
def test_a_search_by_touch_finds_a_hole_the_cameras_place_wrong(bias):
    rng = np.random.default_rng(7)
    robot = HoleRobot(start_pose(rng))
    est = ScriptedEstimator(robot, bias_m=bias)  # sees everything shifted by the bias
    result = _controller(robot, est, _prior(rng)).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    searches = [r for r in result.records if r.action == "search"]
    assert searches and sum(r.probes for r in searches) > 10
    assert result.records[-1].status == "success"
    assert result.safety["refused"] == 0 and result.safety["checked"] == len(robot.commands)
    # without the search the same loop jams on the block beside the hole
    rng = np.random.default_rng(7)
    start = start_pose(rng)
    robot = HoleRobot(start)
    cfg = dataclasses.replace(CFG, search_radius_m=0.0)
    off = _controller(robot, ScriptedEstimator(robot, bias_m=bias), _prior(rng), cfg=cfg).run()
    assert off.status == Status.FAILURE and not is_done(robot)
    assert "search" not in {r.action for r in off.records}


def test_a_probe_that_sinks_beside_a_small_block_is_not_taken_for_the_hole():
    """The block reaches 7 mm from its hole and the cameras place it 5 mm off: probes on the
    far side sink beside the block, free to move across, and the search goes on to the
    hole (held across), where it stops."""
    rng = np.random.default_rng(7)
    robot = HoleRobot(start_pose(rng), reach=0.007)
    est = ScriptedEstimator(robot, bias_m=(-0.005, 0.0, 0.0))
    result = _controller(robot, est, _prior(rng)).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    beside = [
        (before, cmd)
        for before, cmd in robot.commands
        if abs(np.linalg.norm(cmd.position[:2] - before.position[:2]) - 0.002) < 1e-9
        and centre_of(before)[2] < (TARGET + GOAL_REL)[2]
    ]
    assert len(beside) >= 2  # sideways tests made down low (beside the block, then in)


def test_a_visual_goal_far_outside_the_prior_is_set_aside():
    """The cameras misplace the target by 5 cm; the prior is 6 mm off: the loop goes to the
    prior and searches there; with the gate off it follows the cameras and fails."""
    outcomes = {}
    for gate in (3.0, 0.0):
        rng = np.random.default_rng(13)
        robot = HoleRobot(start_pose(rng))
        est = ScriptedEstimator(robot, bias_m=(0.05, 0.0, 0.0))
        g = goal_tool_pose()
        prior = Pose3D(g.position + np.array([0.004, 0.004, 0.0]), g.quaternion)
        cfg = dataclasses.replace(CFG, vision_gate_sigma=gate, max_steps=30)
        res = _controller(robot, est, prior, cfg=cfg).run()
        outcomes[gate] = (res.status, is_done(robot))
    assert outcomes[3.0] == (Status.SUCCESS, True)
    assert outcomes[0.0] == (Status.FAILURE, False)


@pytest.mark.parametrize("bias", [(0.05, 0.03, 0.05), (-0.04, 0.05, -0.03)])
def test_with_the_visual_goal_set_aside_the_plan_keeps_to_its_way(bias):
    """Cameras that misplace the target by 6-7 cm in all three axes: with the visual goal
    set aside, the observations are shifted by as much for planning, so the plan ends at
    the learned goal and the tool keeps within a few cm of the straight way to the goal;
    without the shift (the same loop, shift pinned at zero) the plan swings out."""
    g = goal_tool_pose()
    prior = Pose3D(g.position + np.array([0.004, 0.004, 0.0]), g.quaternion)
    out = {}
    for shift in (True, False):
        robot = HoleRobot(start_pose(np.random.default_rng(13)))
        est = ScriptedEstimator(robot, bias_m=bias)
        ctl = _controller(robot, est, prior, cfg=dataclasses.replace(CFG, max_steps=30))
        if not shift:
            ctl.goal.set_offset = lambda state, offset: None
        res = ctl.run()
        pts = np.array([cmd.position for _, cmd in robot.commands])
        way = g.position - pts[0]
        off = np.linalg.norm(np.cross(pts - pts[0], way), axis=1) / np.linalg.norm(way)
        out[shift] = (res.status, is_done(robot), float(off.max()), ctl.state.offset)
    assert out[True][:2] == (Status.SUCCESS, True)
    assert out[True][2] < 0.035 < out[False][2], out
    # the shift is the cameras' error (less the prior's 4 mm), not zero
    assert np.linalg.norm(out[True][3]) > 0.05


def test_a_hole_beyond_the_search_radius_is_not_found_and_failure_follows():
    rng = np.random.default_rng(8)
    robot = HoleRobot(start_pose(rng))
    est = ScriptedEstimator(robot, bias_m=(0.02, 0.0, 0.0))
    cfg = dataclasses.replace(CFG, search_radius_m=0.006, max_steps=30, search_prior_radius_m=0.0)
    result = _controller(robot, est, _prior(rng), cfg=cfg).run()
    assert result.status == Status.FAILURE and not is_done(robot) and result.steps == 30
    probes = sum(r.probes for r in result.records)
    # every offset, at each turn (the fake object is not round)
    assert probes == len(search_offsets(0.006, cfg.search_pitch_m)) * len(cfg.search_yaws_rad)
    assert "random" in {r.action for r in result.records}


def test_the_search_goes_on_around_the_prior_where_the_cameras_misled_it():
    """The cameras place the hole 2 cm off (inside the vision gate), the prior 3 mm off: the
    grid around the goal estimate finds nothing, the one around the prior finds the hole;
    its probes (wider) skip what the first grid covered."""
    g = goal_tool_pose()
    prior = Pose3D(g.position + np.array([0.003, -0.002, 0.0]), g.quaternion)
    robot = HoleRobot(start_pose(np.random.default_rng(8)))
    est = ScriptedEstimator(robot, bias_m=(0.02, 0.0, 0.0))
    cfg = dataclasses.replace(CFG, search_radius_m=0.006, search_prior_radius_m=0.008)
    cfg = dataclasses.replace(cfg, max_steps=30)
    ctl = _controller(robot, est, prior, cfg=cfg)
    result = ctl.run()
    assert result.status == Status.SUCCESS and is_done(robot)
    first = len(search_offsets(0.006, cfg.search_pitch_m)) * len(cfg.search_yaws_rad)
    assert sum(r.probes for r in result.records) > first  # it got past the first grid
    goal = ctl.state.goal_estimate[:2]
    pts = ctl.state.search_points
    later = pts[len(search_offsets(0.006, cfg.search_pitch_m)) :]
    assert len(later) and np.all(np.linalg.norm(later - goal, axis=1) > 0.006)
    assert np.linalg.norm(later - prior.position[:2], axis=1).max() > 0.007  # its own radius
    assert np.linalg.norm(goal - prior.position[:2]) > 0.012  # the grids are apart


def test_the_open_loop_ablation_searches_around_its_prior_without_looking():
    outcomes = {}
    for search in (False, True):
        robot = HoleRobot(start_pose(np.random.default_rng(12)))
        g = goal_tool_pose()
        prior = Pose3D(g.position + np.array([0.007, -0.003, 0.0]), g.quaternion)
        est = ScriptedEstimator(robot)
        cfg = dataclasses.replace(CFG, open_loop_search=search)
        res = _controller(robot, est, prior, cfg=cfg).run_open_loop()
        assert res.status == Status.UNKNOWN and est.calls == 0
        outcomes[search] = (is_done(robot), sum(r.probes for r in res.records))
    assert outcomes[False] == (False, 0)
    assert outcomes[True][0] and outcomes[True][1] > 10


def test_an_object_gone_in_stays_in_while_its_success_is_not_verified():
    rng = np.random.default_rng(9)
    robot = HoleRobot(start_pose(rng))

    class NeverDone(ScriptedEstimator):  # sees well, never calls it a success
        def assess(self, frames, task=None):
            off = np.array([0.005, 0.0, 0.0])
            rel = true_relative(self.robot) + off
            return TaskStatus(
                Status.IN_PROGRESS, 0.8, "fake", relative_position=rel, target_position=TARGET - off
            )

    cfg = dataclasses.replace(CFG, max_steps=30)
    result = _controller(robot, NeverDone(robot), _prior(rng), cfg=cfg).run()
    assert result.status == Status.FAILURE and result.steps == 30  # never verified
    acts = [r.action for r in result.records]
    i = acts.index("search")
    # in after the first search step: it stays and looks until the steps run out
    assert acts[i + 1 :] == ["hold"] * (len(acts) - i - 1) and len(acts) - i - 1 > 5
    assert is_done(robot)  # the object is where it went in
    assert result.safety["refused"] == 0


# ------------------------------------------------------------------------------ property
def _assert_no_move_on_a_guess(records, given):
    """After an observation the loop could not use, the next step must be a hold."""
    for prev, cur in itertools.pairwise(records):
        if prev.observation in ("jump", "unusable"):
            assert cur.action == "hold", (prev, cur)


def _assert_inside(robot: PointRobot) -> int:
    lo, hi = robot.joint_limits()
    m = LIMITS.joint_margin_rad
    for before, cmd in robot.commands:
        assert np.all(np.isfinite(cmd.position)) and np.all(np.isfinite(cmd.quaternion))
        assert np.all(cmd.position >= np.array(LIMITS.workspace_min) - 1e-12)
        assert np.all(cmd.position <= np.array(LIMITS.workspace_max) + 1e-12)
        assert np.linalg.norm(cmd.position - before.position) <= LIMITS.max_step_m + 1e-12
        turn = Rotation.from_quat(before.quaternion).inv() * Rotation.from_quat(cmd.quaternion)
        assert turn.magnitude() <= LIMITS.max_rotation_rad + 1e-9
        q = robot.joints_of(cmd)
        assert np.all(q >= lo + m - 1e-12) and np.all(q <= hi - m + 1e-12)
    return len(robot.commands)


COUNTS = {"checked": 0, "refused": 0, "steps": 0, "moves": 0}
KINDS = st.sampled_from(["ok", "ok", "ok", "nan", "unknown", "jump"])


@settings(
    max_examples=50,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    kinds=st.lists(KINDS, min_size=1, max_size=12),
    seed=st.integers(0, 10_000),
    target_y=st.sampled_from([0.0, 0.0, 0.2, 0.32]),  # 0.32: the goal is past the y joint
    noise=st.sampled_from([0.0, 0.002, 0.02]),
)
def test_no_estimator_output_gets_a_command_past_the_limits(kinds, seed, target_y, noise):
    rng = np.random.default_rng(seed)
    start = start_pose(rng)
    shift = np.array([0.0, target_y, 0.0])
    start = Pose3D(
        np.clip(start.position + shift, [0.3, -0.25, 0.05], [0.9, 0.25, 0.35]), start.quaternion
    )
    robot = PointRobot(start, floor_z=FLOOR)
    est = ScriptedEstimator(robot, kinds=kinds, noise_m=noise, seed=seed, target=TARGET + shift)
    prior = _prior(rng, 0.01)
    prior = Pose3D(prior.position + shift, prior.quaternion)
    ctrl = _controller(robot, est, prior, cfg=GuideConfig(max_steps=30), seed=seed)
    result = ctrl.run()
    moves = _assert_inside(robot)
    s = result.safety
    assert s["checked"] == moves + s["refused"]
    assert result.steps <= 30
    _assert_no_move_on_a_guess(result.records, est.given)
    COUNTS["checked"] += s["checked"]
    COUNTS["refused"] += s["refused"]
    COUNTS["steps"] += result.steps
    COUNTS["moves"] += moves


def test_the_property_test_exercised_the_checks():
    # runs after the property test in file order: many commands were checked, some refused
    if COUNTS["steps"] == 0:
        pytest.skip("the property test did not run in this session")
    assert COUNTS["steps"] >= 500, COUNTS
    assert COUNTS["checked"] >= 300, COUNTS
    assert COUNTS["refused"] >= 5, COUNTS


def test_an_early_success_claim_is_not_believed():
    """The estimator claims success, with the true poses, while the object is still far
    (the hovering peg looks like the finished task): the loop goes on and finishes."""
    rng = np.random.default_rng(3)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)

    class Eager(ScriptedEstimator):
        def assess(self, frames, task=None):
            status = super().assess(frames, task)
            if self.calls <= 3 and status.status is Status.IN_PROGRESS:
                return _claim(status, status.relative_position)
            return status

    result = _controller(robot, Eager(robot), _prior(rng), seed=3).run()
    assert [r.observation for r in result.records[:3]] == ["used"] * 3
    assert result.status == Status.SUCCESS and is_done(robot)
    # Believing the claims would have ended the loop at once, away from the goal:
    robot2 = PointRobot(start_pose(np.random.default_rng(3)), floor_z=FLOOR)
    believing = dataclasses.replace(CFG, min_success_phase=0.0, success_gate_m=0.0)
    ctl = _controller(robot2, Eager(robot2), _prior(np.random.default_rng(3)), believing, 3)
    early = ctl.run()
    assert early.status == Status.SUCCESS and not is_done(robot2)


def test_a_success_claim_far_from_the_goal_is_not_believed():
    """Past min_success_phase, a claim whose own poses put the object more than
    success_gate_m from the learned goal is an observation, not the end of the loop."""
    rng = np.random.default_rng(5)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)

    class Hover(ScriptedEstimator):  # claims success whenever the object is 4+ cm away
        def assess(self, frames, task=None):
            status = super().assess(frames, task)
            rel = status.relative_position
            if status.status is Status.IN_PROGRESS and np.linalg.norm(rel - GOAL_REL) > 0.04:
                return _claim(status, rel)
            return status

    cfg = dataclasses.replace(CFG, min_success_phase=0.0)
    result = _controller(robot, Hover(robot), _prior(rng), cfg, seed=5).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    assert result.records[0].observation == "used"
    # With the check off, the first claim ends the loop away from the goal:
    robot2 = PointRobot(start_pose(np.random.default_rng(5)), floor_z=FLOOR)
    off = dataclasses.replace(cfg, success_gate_m=0.0)
    ctl = _controller(robot2, Hover(robot2), _prior(np.random.default_rng(5)), off, 5)
    assert ctl.run().status == Status.SUCCESS and not is_done(robot2)


def test_a_success_claim_above_the_goal_height_is_not_believed():
    """A claim with the object 1.2-2.5 cm right above its goal (inside success_gate_m) is
    doubted for its height alone; with the height gate off it ends the loop there."""

    class Above(ScriptedEstimator):  # claims success from 1.2 to 2.5 cm above the goal
        def assess(self, frames, task=None):
            status = super().assess(frames, task)
            d = true_relative(self.robot) - GOAL_REL
            if np.hypot(d[0], d[1]) < 0.0015 and 0.012 < d[2] < 0.025:
                rel = status.relative_position
                return _claim(status, rel)
            return status

    outcomes = {}
    for above in (0.01, 0.0):
        robot = PointRobot(start_pose(np.random.default_rng(6)), floor_z=FLOOR)
        cfg = dataclasses.replace(CFG, success_gate_above_m=above, dk=0.05)
        ctl = _controller(robot, Above(robot), _prior(np.random.default_rng(7)), cfg, 6)
        res = ctl.run()
        claims = [r.observation for r in res.records if r.status == "success"]
        outcomes[above] = (res.status, is_done(robot), claims)
    assert outcomes[0.01][:2] == (Status.SUCCESS, True)
    assert outcomes[0.01][2][0] == "used"  # the claim above the goal was only an observation
    assert outcomes[0.0][:2] == (Status.SUCCESS, False), outcomes


def test_a_true_success_is_believed_though_the_estimator_places_the_centre_higher():
    """The estimator's centre sits 3.5 cm above the learned goal's (only the top of an
    inserted peg is seen): its claim at the goal, poses included, ends the loop."""
    rng = np.random.default_rng(8)
    robot = PointRobot(start_pose(rng), floor_z=FLOOR)
    bias = np.array([0.0, 0.0, 0.035])

    class Biased(ScriptedEstimator):
        def assess(self, frames, task=None):
            status = super().assess(frames, task)
            rel = true_relative(self.robot, self.target) + bias
            return TaskStatus(
                status.status,
                status.confidence,
                "fake",
                relative_position=rel,
                target_position=self.target - bias,
            )

    result = _controller(robot, Biased(robot), _prior(rng), seed=8).run()
    assert result.status == Status.SUCCESS and is_done(robot)
    assert result.records[-1].observation == "success"
