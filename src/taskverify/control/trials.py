"""Robot trials in the simulator: the closed loop beside the open-loop baseline
(docs/design.md §7).

:func:`run_guidance` runs, for each guided task and condition (the paper's: insertion in
``same``, ``background`` and ``novel``; plier_strip in ``camera``), ``trials`` trials. Trial
``i`` uses the condition's instances in turn (:func:`~taskverify.world.scene.condition_instances`)
and a seed derived from the run's seed, the task, the condition and ``i``
(:func:`trial_seed`); :func:`~taskverify.world.trial.setup_trial` makes its scene, the arm's
demo-like start and the robot's miscalibrated goal prior from that seed, so the closed loop
and the open loop of a trial start from exactly the same state. Outcomes are the
simulator's ground truth (``world.is_success()`` after the run), never the estimator's word.

Outputs::

    DIR/guidance/<task>/<condition>.jsonl          one JSON line per trial and mode
    DIR/guidance/<task>/<condition>-trialNN/       PNGs of one closed-loop trial (both cameras)
    DIR/evaluation/metrics.json  "guidance"        docs/design.md §3.2, per task and condition

With the ground-truth :class:`~taskverify.control.oracle.OracleEstimator` (``oracle=True``,
for development) everything goes under ``DIR/guidance/oracle/`` and ``"guidance_oracle"``.

A line carries the hash of everything that determines the trial (guidance config, task spec,
estimator, seed); a re-run skips the trials and modes already in the file with the same hash
and rewrites the file without stale or partial lines first (atomically), so an interrupted
run resumes and never leaves a half-written line under the final name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from taskverify.config import Config, config_hash
from taskverify.control.guidance import GuidanceController, check_guide_config
from taskverify.control.recalibration import ViewFeatures
from taskverify.dataset import Workspace, atomic_path, find_episodes, write_image
from taskverify.errors import InputError
from taskverify.motion import ProMP
from taskverify.tasks import BUILTIN_TASKS, TaskSpec, load_task, require_simulator
from taskverify.tasks.success import goal_error

TRIAL_FORMAT = 14  # bump when a trial's behaviour or record changes for the same config
GUIDED_TASKS = {"insertion": ("same", "background", "novel"), "plier_strip": ("camera",)}
MODES = ("closed", "open")
FRAMES_SAVED = 4  # PNGs of the saved trial: first, two in between, last


def guided_conditions(task: str) -> tuple[str, ...]:
    """The conditions a task is tried in by default (the paper's III-C)."""
    return GUIDED_TASKS.get(task, ("same",))


def default_guided_tasks(ws: Workspace) -> list[TaskSpec]:
    """The tasks ``guide`` tries without ``--task``: the workspace's own
    (:meth:`~taskverify.dataset.Workspace.task_specs`) less the built-in ones the paper
    does not guide (the toolbox); the paper's guided tasks in a workspace of none yet (the
    oracle needs no recordings).

    Raises
    ------
    InputError
        The workspace's tasks are all built-in ones the paper does not guide.
    """
    names = ws.task_names()
    if not names:
        return [load_task(t) for t in GUIDED_TASKS]
    specs = [s for s in ws.task_specs() if s.name in GUIDED_TASKS or s.name not in BUILTIN_TASKS]
    if not specs:
        raise InputError(
            ws.root,
            f"none of the workspace's tasks {names} is guided by default (of the built-in "
            f"tasks, {' and '.join(GUIDED_TASKS)} are): name one with --task",
        )
    return specs


def trial_seed(seed: int, task: str, condition: str, index: int) -> int:
    """Seed of trial ``index``, from the run's seed and the trial's identity."""
    words = [int(seed), zlib.crc32(task.encode()), zlib.crc32(condition.encode()), int(index)]
    return int(np.random.SeedSequence(words).generate_state(1)[0])


def guidance_hash(spec: TaskSpec, cfg: Config, estimator_id: str) -> str:
    """Hash of what determines a trial (not the number of trials)."""
    settings = dataclasses.asdict(cfg.guide)
    settings.pop("trials", None)
    settings.pop("frames_of_trial", None)
    try:
        text = Path(spec.source).read_bytes() if spec.source else repr(spec).encode()
    except OSError:
        text = repr(spec).encode()
    return config_hash(
        settings, hashlib.sha256(text).hexdigest(), estimator_id, int(cfg.seed), TRIAL_FORMAT
    )


# ------------------------------------------------------------------------------ one trial
def run_trial(
    world,
    spec: TaskSpec,
    estimator,
    frames: Callable[[], dict[str, np.ndarray]],
    promp: ProMP,
    cfg: Config,
    *,
    index: int,
    condition: str,
    mode: str,
    keep_frames: bool = False,
    reference_views: Mapping[str, list[ViewFeatures]] | None = None,
) -> tuple[dict[str, Any], list[dict[str, np.ndarray]]]:
    """One trial in ``world`` (a PyBulletWorld with a robot).

    Returns
    -------
    record : dict
        One line of ``DIR/guidance/<task>/<condition>.jsonl`` (without ``config_hash`` and
        ``promp``, which :func:`run_guidance` adds): the outcome by the simulator's ground
        truth, the controller's records, goal and calibration errors (metres, radians).
    frames : list of dict camera name -> (H, W, 3) uint8
        With ``keep_frames``, the frames the controller saw; else empty.

    Raises
    ------
    InputError
        An unknown ``mode``.
    """
    from taskverify.world.scene import condition_instances
    from taskverify.world.trial import setup_trial

    if mode not in MODES:
        raise InputError(None, f"unknown mode {mode!r}; modes are {MODES}", "mode")
    instances = condition_instances(spec, condition)
    instance = instances[index % len(instances)].name
    seed = trial_seed(cfg.seed, spec.name, condition, index)
    scene = setup_trial(world, instance, seed=seed, condition=condition, cfg=cfg.guide)
    seen: list[dict[str, np.ndarray]] = []
    truth: list[list[float]] = []  # the true relative position at each frame (diagnosis)

    def grab() -> dict[str, np.ndarray]:
        f = frames()
        if keep_frames:
            seen.append(f)
        truth.append(true_relative(world).round(6).tolist())
        return f

    if callable(getattr(estimator, "reset", None)):
        estimator.reset()  # a new scene: forget what an earlier trial saw
    controller = GuidanceController(
        world.robot,
        estimator,
        promp,
        grab,
        spec.name,
        cfg=cfg.guide,
        goal_prior=scene.believed_goal,
        centre_in_tool=world.object_geometry.centre,
        yaw_symmetry=world.instance.yaw_symmetry,
        rng=seed,
        cameras=world.cameras,  # the calibration the robot has (nominal)
        reference_views=reference_views,
    )
    t0 = time.perf_counter()
    result = controller.run() if mode == "closed" else controller.run_open_loop()
    seconds = time.perf_counter() - t0
    err = goal_error(spec, world.instance, world.object_pose(), world.target_pose())
    cal_m, cal_rad = scene.calibration_error
    record = {
        "trial": int(index),
        "mode": mode,
        "task": spec.name,
        "condition": condition,
        "instance": instance,
        "seed": seed,
        "success": bool(world.is_success()),
        "declared": str(result.status),
        "steps": int(result.steps),
        "time_s": round(seconds, 3),
        "statuses": [r.status for r in result.records],
        "actions": [r.action for r in result.records],
        "goal_error": {k: round(float(v), 6) for k, v in dataclasses.asdict(err).items()},
        "calibration_error_m": round(float(cal_m), 6),
        "calibration_error_rad": round(float(cal_rad), 6),
        "safety": result.safety,
        "goal_estimate": result.goal_estimate,
        "cameras": result.cameras,
        "camera_bump_deg": camera_bumps(world),
        "records": [dataclasses.asdict(r) for r in result.records],
        "true_relative": truth,
        "estimator_error_m": estimator_error(result.records, truth),
    }
    return record, seen


def camera_bumps(world) -> dict[str, float]:
    """Ground truth for the record: how far each rendering camera is turned from the
    calibration the robot has, degrees (0 outside the ``camera`` condition)."""
    nominal, actual = world.cameras, getattr(world, "render_cameras", world.cameras)
    out = {}
    for name, cam in nominal.items():
        turn = Rotation.from_matrix(actual[name].R @ cam.R.T).magnitude()
        out[name] = round(float(np.degrees(turn)), 3)
    return out


def true_relative(world) -> np.ndarray:
    """The true position of the object's centre relative to the target's, (3,) metres."""
    from taskverify.control.oracle import centre_in_world

    return centre_in_world(world.object_geometry, world.object_pose()) - centre_in_world(
        world.target_geometry, world.target_pose()
    )


def estimator_error(records, truth: list[list[float]]) -> float | None:
    """Median 3-D distance (m) between the observed and the true relative positions over a
    trial's observations (records and truths are one per frame), or None without any."""
    errs = [
        float(np.linalg.norm(np.subtract(r.relative_position, t)))
        for r, t in zip(records, truth, strict=False)
        if r.relative_position is not None
    ]
    return round(float(np.median(errs)), 6) if errs else None


# ------------------------------------------------------------------------------ files
def read_trials(path: Path) -> list[dict[str, Any]]:
    """The parsable trial lines of a ``.jsonl`` file (a partial last line is skipped)."""
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        try:
            doc = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(doc, dict) and "trial" in doc and "mode" in doc:
            out.append(doc)
    return out


def _keep_current(path: Path, h: str) -> dict[tuple[int, str], dict]:
    """Trials of ``path`` with hash ``h``; the file is rewritten without the others."""
    lines = read_trials(path)
    keep = {(d["trial"], d["mode"]): d for d in lines if d.get("config_hash") == h}
    raw = path.read_text(encoding="utf-8").splitlines() if path.is_file() else []
    if len(raw) != len(keep):
        with atomic_path(path) as tmp:
            tmp.write_text("".join(json.dumps(d) + "\n" for d in keep.values()), encoding="utf-8")
    return keep


def _append(path: Path, record: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as f:
        f.write(json.dumps(record) + "\n")
        f.flush()
        os.fsync(f.fileno())


def save_frames(
    folder: Path, frames: list[dict[str, np.ndarray]], n: int = FRAMES_SAVED
) -> list[Path]:
    """A few of a trial's frames as PNGs (cameras side by side), evenly spread in time."""
    if not frames:
        return []
    idx = sorted({round(i) for i in np.linspace(0, len(frames) - 1, min(n, len(frames)))})
    out = []
    for i in idx:
        row = np.concatenate([frames[i][c] for c in sorted(frames[i])], axis=1)
        path = folder / f"step-{i:02d}.png"
        write_image(path, row)
        out.append(path)
    return out


def summarize(folder: Path, h: str) -> dict[str, dict[str, Any]]:
    """Per condition: closed-loop and open-loop counts and rates of the trials with hash ``h``."""
    out: dict[str, dict[str, Any]] = {}
    for path in sorted(folder.glob("*.jsonl")):
        docs = [d for d in read_trials(path) if d.get("config_hash") == h]
        closed = [d for d in docs if d["mode"] == "closed"]
        opened = [d for d in docs if d["mode"] == "open"]
        if not docs:
            continue

        def rate(ds):
            return None if not ds else sum(d["success"] for d in ds) / len(ds)

        out[path.stem] = {
            "trials": len(closed),
            "successes": sum(d["success"] for d in closed),
            "rate": rate(closed),
            "open_loop_rate": rate(opened),
            "mean_steps": float(np.mean([d["steps"] for d in closed])) if closed else None,
            "open_loop_trials": len(opened),
            "open_loop_successes": sum(d["success"] for d in opened),
            "mean_time_s": float(np.mean([d["time_s"] for d in closed])) if closed else None,
            "declared_success": sum(d["declared"] == "success" for d in closed),
            "estimator_error_mm": _median_mm(d.get("estimator_error_m") for d in closed),
            "refused_commands": sum(d["safety"].get("refused", 0) for d in docs),
            "checked_commands": sum(d["safety"].get("checked", 0) for d in docs),
        }
    return out


def _median_mm(values) -> float | None:
    v = [x for x in values if x is not None]
    return round(1000.0 * float(np.median(v)), 2) if v else None


# ------------------------------------------------------------------------------ the stage
def reference_views(ws: Workspace, task: str, n: int) -> dict[str, list[ViewFeatures]]:
    """The features of the first frame per camera of the task's first ``n`` recorded
    demonstrations: views the cameras took with their calibration (``{}`` when there are
    none, or ``n`` is 0)."""
    views: dict[str, list[ViewFeatures]] = {}
    folder = ws.episodes_dir(task, "demo")
    if n <= 0 or not folder.is_dir():
        return views
    for ep in find_episodes(folder)[:n]:
        if len(ep):
            for cam, img in ep.images(0).items():
                views.setdefault(cam, []).append(ViewFeatures.of(img))
    return views


def load_promp(ws: Workspace, spec: TaskSpec, oracle: bool) -> tuple[ProMP, str]:
    """The task's ProMP: the model's; for the oracle also the extraction's, or one fitted to
    scripted demonstrations' ground truth. Returns it and where it came from."""
    path = ws.models / "promp" / f"{spec.name}.npz"
    if path.is_file():
        return ProMP.load(path), "model"
    if not oracle:
        raise InputError(path, f"missing: run `taskverify train {ws.root}` first")
    traj = ws.extraction(spec.name) / "trajectories.json"
    if traj.is_file():
        from taskverify.status.promp_fit import fit_task_promp

        return fit_task_promp(ws, spec), "extraction"
    from taskverify.control.oracle import truth_promp

    return truth_promp(spec, seed=0), "truth"


def _estimator_id(ws: Workspace, oracle: bool, pixel_noise: float) -> str:
    if oracle:
        return f"oracle:{pixel_noise:g}"
    done = ws.models / "done.json"
    man = ws.models / "estimator.json"
    text = done.read_text() if done.is_file() else (man.read_text() if man.is_file() else "")
    return "model:" + hashlib.sha256(text.encode()).hexdigest()[:16]


def run_guidance(
    workspace: Workspace | str | os.PathLike,
    tasks: Sequence[str | TaskSpec] | None = None,
    cfg: Config | None = None,
    *,
    conditions: Sequence[str] | None = None,
    trials: int | None = None,
    modes: Sequence[str] = MODES,
    estimator=None,
    oracle: bool = False,
    pixel_noise: float = 1.0,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
    stats: dict[str, int] | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Robot trials for every guided task (see the module docstring).

    Parameters
    ----------
    workspace : Workspace or path
        Needs ``models/`` (the estimator and the ProMPs) unless ``oracle``.
    tasks : sequence of task names or specs, optional
        Names resolve in the workspace (its kept spec first, then the built-in task);
        default: :func:`default_guided_tasks`. Every task needs the simulator fields.
    cfg : Config, optional
        ``cfg.guide`` drives the loop, ``cfg.seed`` the trials' seeds.
    conditions : sequence of str, optional
        Default: each task's :func:`guided_conditions`.
    trials : int, optional
        Per task and condition (default ``cfg.guide.trials``).
    modes : sequence of ``"closed"``, ``"open"``
    estimator : object with ``assess``, optional
        Default: ``TaskStatusEstimator.load(DIR/models)`` (or the oracle).
    oracle : bool
        Use the ground-truth :class:`OracleEstimator` with ``pixel_noise`` (pixels).
    progress : bool, optional
        A progress bar (default: when stderr is a terminal).
    log : callable, optional
        Receives one line per finished condition.
    stats : dict, optional
        Gets ``"ran"``: the trials run now (0 when everything was up to date).

    Returns
    -------
    guidance : dict task -> condition -> summary
        What was merged into ``metrics.json`` under ``guidance`` (``guidance_oracle``).
    """
    from taskverify.dataset.metrics_file import update_metrics
    from taskverify.world.scene import check_condition
    from taskverify.world.sim import PyBulletWorld

    ws = workspace if isinstance(workspace, Workspace) else Workspace(workspace)
    cfg = cfg or Config()
    check_guide_config(cfg.guide, "--set")  # before any trial file is touched
    if ws.manifest_path.exists():
        ws.check()  # a workspace of another version is refused before its tasks are read
    n_trials = cfg.guide.trials if trials is None else int(trials)
    if n_trials < 0:
        raise InputError("--trials", f"expected a number >= 0, got {n_trials}")
    for m in modes:
        if m not in MODES:
            raise InputError(None, f"unknown mode {m!r}; modes are {MODES}", "modes")
    if tasks:
        specs = [t if isinstance(t, TaskSpec) else ws.task_spec(t) for t in tasks]
    else:
        specs = default_guided_tasks(ws)
    for spec in specs:
        require_simulator(spec, "guide")
    if oracle and not ws.manifest_path.exists():
        ws.create(profile=cfg.profile_name, seed=cfg.seed)  # the oracle needs no recordings
    ws.check()
    root = ws.root / "guidance" / ("oracle" if oracle else "")
    if estimator is None and not oracle and not (ws.models / "estimator.json").is_file():
        raise InputError(
            ws.models, f"no trained model: run `taskverify train {ws.root}` first (or --oracle)"
        )
    if "closed" in modes and estimator is None and not oracle:
        from taskverify.status import TaskStatusEstimator

        # The target rests during a trial: remember where it was seen (reset per trial).
        # The loop judges a success claim against where the arm itself is (its height above
        # the goal estimate, its distance from it; ClaimGate.far), which the
        # estimator's approach gate can only guess from the cameras; with both, guidance did
        # no better (docs/results.md), so the loop does without the gate.
        estimator = TaskStatusEstimator.load(
            ws.models, static_target=cfg.guide.static_target, approach_gate=False
        )
    show = sys.stderr.isatty() if progress is None else progress
    summary: dict[str, dict[str, dict[str, Any]]] = {}
    ran = 0
    for spec in specs:
        conds = [check_condition(c) for c in (conditions or guided_conditions(spec.name))]
        known = getattr(estimator, "specs", None)
        if not oracle and "closed" in modes and known is not None and spec.name not in known:
            raise InputError(
                ws.models, f"the model was not trained for {spec.name!r} (it knows {sorted(known)})"
            )
        promp, source = load_promp(ws, spec, oracle)
        refs = reference_views(ws, spec.name, cfg.guide.reference_views)
        h = guidance_hash(spec, cfg, _estimator_id(ws, oracle, pixel_noise) + ":" + source)
        folder = root / spec.name
        with PyBulletWorld(spec, robot=True) as world:
            if oracle:
                from taskverify.control.oracle import OracleEstimator

                est = OracleEstimator(world, pixel_noise, rng=cfg.seed)
                frames = est.frames
            else:
                est, frames = estimator, world.render
            for cond in conds:
                path = folder / f"{cond}.jsonl"
                done = _keep_current(path, h)
                todo = [(i, m) for i in range(n_trials) for m in modes if (i, m) not in done]
                if log and todo:
                    log(
                        f"guide {spec.name} ({cond}): {len(todo)} trials to run "
                        f"({', '.join(modes)} loop), {len(done)} already done"
                    )
                bar = None
                if show and todo:
                    from tqdm import tqdm

                    bar = tqdm(total=len(todo), desc=f"guide {spec.name} ({cond})", unit="trial")
                for i, mode in todo:
                    keep = mode == "closed" and i == cfg.guide.frames_of_trial
                    if oracle:
                        est.rng = np.random.default_rng(trial_seed(cfg.seed, spec.name, cond, i))
                    record, seen = run_trial(
                        world,
                        spec,
                        est,
                        frames,
                        promp,
                        cfg,
                        index=i,
                        condition=cond,
                        mode=mode,
                        keep_frames=keep,
                        reference_views=refs,
                    )
                    record["config_hash"] = h
                    record["promp"] = source
                    _append(path, record)
                    ran += 1
                    if keep:
                        save_frames(folder / f"{cond}-trial{i:02d}", seen)
                    if bar:
                        bar.update(1)
                if bar:
                    bar.close()
        summary[spec.name] = summarize(folder, h)
        if log:
            for cond, s in summary[spec.name].items():
                log(_line(spec.name, cond, s))
    if stats is not None:
        stats["ran"] = ran
    key = "guidance_oracle" if oracle else "guidance"
    if any(summary.values()):
        update_metrics(ws.metrics_json, **{key: {t: s for t, s in summary.items() if s}})
    return summary


def _line(task: str, cond: str, s: dict[str, Any]) -> str:
    def pct(v):
        return "  -  " if v is None else f"{100 * v:3.0f} %"

    steps = "-" if s["mean_steps"] is None else f"{s['mean_steps']:.1f}"
    secs = "-" if s["mean_time_s"] is None else f"{s['mean_time_s']:.1f}"
    return (
        f"{task} ({cond}): closed loop {s['successes']}/{s['trials']} {pct(s['rate'])}, "
        f"open loop {s['open_loop_successes']}/{s['open_loop_trials']} "
        f"{pct(s['open_loop_rate'])}; {steps} steps, {secs} s per trial"
    )


__all__ = [
    "GUIDED_TASKS",
    "MODES",
    "default_guided_tasks",
    "guided_conditions",
    "read_trials",
    "run_guidance",
    "run_trial",
    "summarize",
    "trial_seed",
]
