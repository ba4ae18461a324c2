"""Recording: resumable, seeded, worker-independent; episode plans have the right shape."""

from __future__ import annotations

import json

import numpy as np
import pytest

from taskverify.dataset import Workspace, find_episodes
from taskverify.tasks import load_task
from taskverify.world.episodes import demo_plan, eval_plan, success_plan
from taskverify.world.record import plan_jobs, record_task
from taskverify.world.sim import PyBulletWorld

from .conftest import TINY, small_spec


def test_rerun_skips_finished_and_redoes_unfinished_episodes(tmp_path):
    spec = small_spec("toolbox", ("red_toolbox",))
    first = record_task(tmp_path, spec, TINY, seed=1, progress=False)
    assert first.recorded == 3 and first.frames == 3 + 2 + 4
    again = record_task(tmp_path, spec, TINY, seed=1, progress=False)
    assert again.recorded == 0
    # an interrupted episode (no manifest) is redone, and only it
    ws = Workspace(tmp_path)
    victim = find_episodes(ws.episodes_dir(spec.name, "eval"))[0]
    (victim.root / "episode.json").unlink()
    (victim.root / "junk.tmp").write_text("half-written")
    third = record_task(tmp_path, spec, TINY, seed=1, progress=False)
    assert third.recorded == 1 and third.frames == 4
    assert not (victim.root / "junk.tmp").exists()
    assert ws.is_done(
        "recordings", plan_jobs(ws, spec, TINY, "same", 1)[0].config_hash, f"{spec.name}-same"
    )
    # another seed is another config: everything is redone
    fourth = record_task(tmp_path, spec, TINY, seed=2, progress=False)
    assert fourth.recorded == 3


def test_output_does_not_depend_on_the_number_of_workers(tmp_path):
    spec = small_spec("plier_strip", ("red_plier_yellow_strip",))
    cfg = TINY.__class__(
        demos_per_instance=1,
        demo_frames=2,
        success_captures=0,
        eval_episodes_per_instance=1,
        eval_frames=2,
        background_episodes=0,
    )
    one = record_task(tmp_path / "one", spec, cfg, seed=3, workers=1, progress=False)
    two = record_task(tmp_path / "two", spec, cfg, seed=3, workers=2, progress=False)
    assert one.recorded == two.recorded == 2
    for kind in ("demo", "eval"):
        a = find_episodes(Workspace(tmp_path / "one").episodes_dir(spec.name, kind))[0]
        b = find_episodes(Workspace(tmp_path / "two").episodes_dir(spec.name, kind))[0]
        assert json.dumps(a.meta["frames"]) == json.dumps(b.meta["frames"])
        np.testing.assert_array_equal(a.image(1, "side"), b.image(1, "side"))


def die_once(job):
    """Runs in a worker: the first episode kills its worker process, as ``kill -9`` would."""
    import os

    from taskverify.world.record import record_episode

    marker = os.path.join(os.path.dirname(os.path.dirname(job.folder)), "killed")
    if not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(9)
    return record_episode(job)


def test_a_worker_that_dies_does_not_hang_the_run(tmp_path, monkeypatch):
    from taskverify.world import record

    monkeypatch.setattr(record, "_RUNNER", die_once)
    spec = small_spec("toolbox", ("red_toolbox",))
    cfg = TINY.__class__(demo_frames=2, success_captures=1, eval_frames=2, background_episodes=0)
    s = record_task(tmp_path, spec, cfg, seed=1, workers=2, progress=False)
    assert (Workspace(tmp_path).recordings(spec.name) / "killed").exists()
    assert s.recorded == 3
    assert len(find_episodes(Workspace(tmp_path).episodes_dir(spec.name, "eval"))) == 1


@pytest.fixture(scope="module")
def planning_world():
    w = PyBulletWorld(load_task("insertion"), sensor_noise=False)
    yield w
    w.close()


def _success_fraction(world, plan):
    hits = 0
    for st in plan:
        world.set_target_pose(st.target_pose)
        world.set_object_pose(st.object_pose)
        hits += world.is_success()
    return hits / len(plan)


@pytest.mark.parametrize("n_frames", [20, 60, 170])
def test_eval_episodes_mix_success_and_near_misses(planning_world, n_frames):
    w = planning_world
    fractions, touched = [], 0
    for k, inst in enumerate(w.spec.instances):
        w.reset(inst.name, seed=k)
        plan = eval_plan(w, np.random.default_rng(k), n_frames)
        assert len(plan) == n_frames
        fractions.append(_success_fraction(w, plan))
        segs = {st.segment for st in plan}
        assert {"approach", "hold"} <= segs and segs & {"touch", "hover"}
        for st in plan:
            w.set_object_pose(st.object_pose)
            assert not w.in_contact(), (inst.name, st.segment)
            touched += st.segment == "touch" and w.min_distance(0.002) < 0.0015
        phases = [st.phase for st in plan if st.phase is not None]
        assert all(0.0 <= p <= 1.0 for p in phases)
    assert 0.25 <= np.mean(fractions) <= 0.55
    assert min(fractions) > 0.15 and max(fractions) < 0.65
    assert touched > 0  # misaligned pegs come to rest on the block


def test_plans_are_seeded(planning_world):
    w = planning_world
    w.reset("red_square_peg", seed=9)
    a = demo_plan(w, np.random.default_rng(4), 15)
    b = demo_plan(w, np.random.default_rng(4), 15)
    c = demo_plan(w, np.random.default_rng(5), 15)
    assert all(x.object_pose == y.object_pose for x, y in zip(a, b, strict=True))
    assert any(x.object_pose != y.object_pose for x, y in zip(a, c, strict=True))


def test_demos_start_spread_out_and_finish_the_task(planning_world):
    w = planning_world
    starts = []
    for k in range(6):
        w.reset("blue_round_peg", seed=k)
        plan = demo_plan(w, np.random.default_rng(k), 30)
        g = w.goal_pose().position
        d0 = np.linalg.norm(plan[0].object_pose.position - g)
        assert d0 > 0.09
        starts.append(plan[0].object_pose.position - g)
        w.set_object_pose(plan[-1].object_pose)
        assert w.is_success()
        steps = np.linalg.norm(np.diff([s.object_pose.position for s in plan], axis=0), axis=1)
        assert steps.max() < 0.5 * d0  # smooth: no jumps
    spread = np.std(np.asarray(starts)[:, :2], axis=0)
    assert np.all(spread > 0.04)


def test_success_captures_place_the_assembly_around_the_table(planning_world):
    w = planning_world
    w.reset("yellow_wide_peg", seed=1)
    plan = success_plan(w, np.random.default_rng(1), 12)
    xy = np.array([st.target_pose.position[:2] for st in plan])
    yaws = np.array([st.target_pose.yaw() for st in plan])
    assert np.ptp(xy[:, 0]) > 0.08 and np.ptp(xy[:, 1]) > 0.1 and np.ptp(yaws) > 2.0
    assert {st.hand for st in plan} == {True, False}
    for st in plan:
        w.set_target_pose(st.target_pose)
        w.set_object_pose(st.object_pose)
        assert w.is_success() and not w.in_contact() and st.phase == 1.0


def test_background_captures_show_the_empty_scene(tmp_path):
    import dataclasses

    spec = small_spec("insertion", ("red_square_peg", "green_chair_leg"))
    cfg = dataclasses.replace(
        TINY,
        demos_per_instance=0,
        success_captures=0,
        eval_episodes_per_instance=0,
        background_episodes=2,
        background_frames=2,
    )
    s = record_task(tmp_path, spec, cfg, seed=3, progress=False)
    assert s.recorded == 2 and s.frames == 4  # one set per task, not per instance
    eps = find_episodes(Workspace(tmp_path).episodes_dir(spec.name, "background"))
    assert [e.root.name for e in eps] == ["empty-same-00", "empty-same-01"]
    for ep in eps:
        assert ep.kind == "background" and ep.split == "learned"
        for cam in ep.cameras:
            mask = ep.mask(0, cam)
            labels = ep.meta["mask_labels"]
            assert not np.isin(mask, [labels["object"], labels["target"], labels["hand"]]).any()
            assert ep.image(0, cam).std() > 2  # a table, not a blank frame


def test_the_recording_keeps_its_spec_and_refuses_another_of_the_name(tiny_recording):
    from taskverify.errors import InputError
    from tests.test_bad_input import snapshot

    root, spec, _ = tiny_recording
    ws = Workspace(root)
    assert load_task(ws.kept_spec_path("insertion")) == spec  # the small spec, not the built-in
    assert ws.task_specs() == [spec] and ws.task_spec("insertion") == spec
    before = snapshot(root)
    with pytest.raises(InputError, match="differs from the spec of 'insertion'"):
        record_task(root, load_task("insertion"), TINY, condition="same", seed=7, progress=False)
    assert snapshot(root) == before
