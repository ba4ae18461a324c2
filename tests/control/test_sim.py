"""Guidance in the simulator: a ground-truth estimator finishes an insertion; the open loop,
with the same calibration error, mostly jams; trials are written, resumed and summarised."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.cli.main import main
from taskverify.config import Config
from taskverify.control.oracle import OracleEstimator, truth_promp
from taskverify.control.recalibration import CameraCheck, image_shift, view_turn
from taskverify.control.trials import camera_bumps, read_trials, run_guidance, run_trial
from taskverify.dataset import Workspace, read_json
from taskverify.types import Pose3D, Status
from taskverify.world.sim import PyBulletWorld
from taskverify.world.trial import START_MIN_VISIBLE, setup_trial

from ..world.conftest import small_spec

PEGS = ("red_square_peg", "blue_round_peg")


@pytest.fixture(scope="module")
def spec():
    return small_spec("insertion", PEGS)


@pytest.fixture(scope="module")
def promp(spec):
    return truth_promp(spec, demos_per_instance=2, frames=30)


@pytest.fixture(scope="module")
def world(spec):
    w = PyBulletWorld(spec, robot=True)
    yield w
    w.close()


def test_ik_preview_does_not_move_the_arm(world):
    scene = setup_trial(world, "red_square_peg", seed=3)
    robot = world.robot
    q0, obj0 = robot.joint_positions(), world.object_pose()
    assert obj0 == robot.end_effector_pose()
    near = Pose3D(scene.start.position + np.array([0.02, 0.0, -0.01]), scene.start.quaternion)
    q = robot.preview_ik(near)
    assert q is not None and q.shape == (7,) and not np.allclose(q, q0)
    assert robot.preview_ik(Pose3D(np.array([3.0, 0.0, 0.2]))) is None
    np.testing.assert_array_equal(robot.joint_positions(), q0)
    assert world.object_pose() == obj0


def test_trial_setup_is_deterministic_and_miscalibrated(world):
    a = setup_trial(world, "blue_round_peg", seed=11, condition="background")
    b = setup_trial(world, "blue_round_peg", seed=11, condition="background")
    assert a.start == b.start and a.believed_goal == b.believed_goal
    assert world.robot.end_effector_pose().position == pytest.approx(a.start.position, abs=5e-4)
    cal_m, cal_rad = a.calibration_error
    g = Config().guide
    assert 0.5 * g.calibration_error_m - 1e-6 <= cal_m <= g.calibration_error_m + 1e-6
    assert cal_rad > 0.02
    assert world.goal_error()[0] > 0.08  # starts well away from the goal
    # both cameras see the target and most of the held object at the start
    for view in world.observe().truth["views"].values():
        assert view["target"]["visible"]
        assert view["object"]["visible_fraction"] >= START_MIN_VISIBLE


def test_a_ground_truth_estimator_finishes_an_insertion(world, spec, promp):
    est = OracleEstimator(world, pixel_noise=0.0)
    rec, seen = run_trial(
        world,
        spec,
        est,
        est.frames,
        promp,
        Config(),
        index=1,
        condition="same",
        mode="closed",
        keep_frames=True,
    )
    assert rec["instance"] == "blue_round_peg"
    assert rec["success"] and world.is_success()  # the sim's truth
    assert rec["declared"] == Status.SUCCESS and rec["statuses"][-1] == "success"
    assert rec["steps"] <= 20 and rec["safety"]["refused"] == 0
    assert rec["calibration_error_m"] > 0.007  # it succeeded despite the calibration error
    assert len(seen) == rec["steps"] + 1 and all(f["base"].shape == (320, 400, 3) for f in seen)
    assert len(rec["true_relative"]) == len(rec["records"]) == len(seen)
    assert rec["estimator_error_m"] < 1e-4  # noise-free oracle: the truth, triangulated
    assert rec["camera_bump_deg"] == {"base": 0.0, "side": 0.0}  # condition "same"


def test_the_record_measures_the_bump_of_each_camera(world):
    setup_trial(world, "red_square_peg", seed=4, condition="camera")
    bumps = camera_bumps(world)
    assert sorted(bumps) == ["base", "side"]
    assert all(1.9 <= b <= 4.1 for b in bumps.values()), bumps
    setup_trial(world, "red_square_peg", seed=4, condition="same")
    assert camera_bumps(world) == {"base": 0.0, "side": 0.0}


def test_a_bumped_cameras_turn_is_found_against_a_view_from_another_scene(world):
    """The registration of the first trial view against a view taken with the calibration
    (another scene: the target elsewhere, the arm elsewhere, other light) finds each rendering
    camera's bump to a fraction of a degree, and a camera that was not bumped is left."""
    setup_trial(world, "red_square_peg", seed=21, condition="same")
    refs = {n: [img] for n, img in world.render().items()}
    setup_trial(world, "blue_round_peg", seed=4, condition="camera")
    views = world.render()
    for name, cam in world.cameras.items():
        rot, n = view_turn(cam, refs[name][0], views[name])
        assert rot is not None and n >= 40, (name, n)
        true = world.render_cameras[name].R @ cam.R.T  # the bump, camera frame
        err = rot * Rotation.from_matrix(true).inv()
        assert math.degrees(err.magnitude()) < 0.15, (name, math.degrees(err.magnitude()))
        assert image_shift(cam, err) < 1.0
    check = CameraCheck(world.cameras)
    check.register(views, refs)
    assert sorted(check.corrected) == ["base", "side"]
    setup_trial(world, "blue_round_peg", seed=5, condition="same")
    check = CameraCheck(world.cameras)
    check.register(world.render(), refs)
    assert sorted(check.registered) == ["base", "side"] and check.corrected == {}


def test_open_loop_with_calibration_error_mostly_jams(world, spec, promp):
    outcomes = []
    for i in range(4):
        rec, _ = run_trial(
            world, spec, None, dict, promp, Config(), index=i, condition="same", mode="open"
        )
        assert rec["declared"] == Status.UNKNOWN and set(rec["statuses"]) == {"unknown"}
        outcomes.append(rec["success"])
        assert rec["goal_error"]["lateral"] > 0.002  # left where the prior said
    assert sum(outcomes) <= 1, outcomes


def test_guidance_stage_writes_resumes_and_summarises(tmp_path, spec):
    ws = Workspace(tmp_path / "ws")
    ws.create(profile="quick", seed=0)
    cfg = Config()
    out = run_guidance(ws, [spec], cfg, conditions=["same"], trials=1, oracle=True)
    path = ws.root / "guidance" / "oracle" / "insertion" / "same.jsonl"
    lines = read_trials(path)
    assert sorted(d["mode"] for d in lines) == ["closed", "open"]
    closed = next(d for d in lines if d["mode"] == "closed")
    assert closed["success"] and closed["promp"] == "truth"
    assert closed["time_s"] > 0 and len(closed["statuses"]) == closed["steps"] + 1
    s = out["insertion"]["same"]
    assert s["trials"] == 1 and s["successes"] == 1 and s["rate"] == 1.0
    assert s["open_loop_rate"] == 0.0 and s["mean_steps"] == closed["steps"]
    metrics = read_json(ws.metrics_json)
    assert metrics["guidance_oracle"]["insertion"]["same"] == json.loads(json.dumps(s))
    pngs = sorted((path.parent / "same-trial00").glob("*.png"))
    assert 2 <= len(pngs) <= 4
    # resumed: nothing is redone
    before = path.read_text()
    stats = {}
    again = run_guidance(ws, [spec], cfg, conditions=["same"], trials=1, oracle=True, stats=stats)
    assert path.read_text() == before and again == out and stats == {"ran": 0}
    # another config: the old lines are dropped, the open loop alone is redone
    cfg2 = dataclasses.replace(cfg, guide=dataclasses.replace(cfg.guide, lift_m=0.005))
    run_guidance(ws, [spec], cfg2, conditions=["same"], trials=1, modes=("open",), oracle=True)
    lines = read_trials(path)
    assert [d["mode"] for d in lines] == ["open"]
    assert lines[0]["config_hash"] != closed["config_hash"]


def test_guide_verb_errors_are_one_line_and_exit_2(tmp_path, capsys):
    root = tmp_path / "ws"
    Workspace(root).create(profile="quick", seed=0)
    assert main(["guide", str(root), "--task", "insertion", "--trials", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "taskverify train" in err[0]
    assert main(["guide", str(root), "--oracle", "--condition", "moon", "--trials", "0"]) == 2
    assert "unknown condition" in capsys.readouterr().err
    assert main(["guide", str(tmp_path / "nowhere")]) == 2


def test_a_model_without_the_task_is_refused_before_any_trial(tmp_path, spec):
    from types import SimpleNamespace

    from taskverify.errors import InputError

    ws = Workspace(tmp_path / "ws")
    ws.create(profile="quick", seed=0)
    (ws.models / "promp").mkdir(parents=True)
    truth_promp(spec, demos_per_instance=1, frames=10).save(ws.models / "promp" / "insertion.npz")
    (ws.models / "estimator.json").write_text("{}")
    est = SimpleNamespace(specs={"toolbox": None}, assess=None)
    with pytest.raises(InputError, match="not trained for 'insertion'"):
        run_guidance(ws, [spec], Config(), trials=1, estimator=est)
    assert not (ws.root / "guidance").exists()


@pytest.mark.slow
def test_guide_verb_runs_oracle_trials(tmp_path, capsys):
    root = tmp_path / "ws"
    args = ["guide", str(root), "--oracle", "--task", "insertion", "--condition", "novel"]
    assert main([*args, "--trials", "2"]) == 0
    out = capsys.readouterr().out
    assert "insertion (novel): closed loop" in out
    lines = read_trials(root / "guidance" / "oracle" / "insertion" / "novel.jsonl")
    assert len(lines) == 4
    assert {d["instance"] for d in lines} == {"green_chair_leg", "purple_square_peg"}
