"""Guidance timing: seconds per control step and per trial, and where a step's time goes.

Runs a few closed-loop insertion trials in the simulator and the same trials open-loop (the
baseline, measured in the same run: no camera, no estimator), with the ground-truth oracle
estimator by default or the trained model of a workspace (``--model DIR``). A step is one
command (or hold) and one observation; its time splits into rendering both cameras, the
estimator, the safety layer's IK preview, the arm's motion (IK every millimetre with
contact checks) and the controller's own planning (ProMP conditioning, phase, goal).
Timings on a shared machine vary; compare the ratios.

Run: ``python benchmarks/bench_guide.py [--task insertion] [--trials 3] [--model DIR]`` (a
script, not a test; about a minute with the oracle).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from taskverify.config import Config
from taskverify.control.oracle import OracleEstimator, truth_promp
from taskverify.control.trials import run_trial
from taskverify.motion import ProMP
from taskverify.tasks import load_task
from taskverify.world.sim import PyBulletWorld


class Clock:
    """Seconds spent per named part."""

    def __init__(self):
        self.s: dict[str, float] = {}

    def wrap(self, name, fn):
        def timed(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                self.s[name] = self.s.get(name, 0.0) + time.perf_counter() - t

        return timed


class TimedRobot:
    """The world's robot with its motion and IK preview timed."""

    def __init__(self, robot, clock: Clock):
        self._r = robot
        self.move_to = clock.wrap("arm motion (move_to)", robot.move_to)
        self.preview_ik = clock.wrap("safety IK preview", robot.preview_ik)
        self.teleport = clock.wrap("trial set-up (scene, start)", robot.teleport)

    def __getattr__(self, name):
        return getattr(self._r, name)


class TimedWorld:
    """A world whose ``robot`` is timed (everything else passes through)."""

    def __init__(self, world, clock: Clock):
        self._w = world
        self.robot = TimedRobot(world.robot, clock)
        self.reset = clock.wrap("trial set-up (scene, start)", world.reset)

    def __getattr__(self, name):
        return getattr(self._w, name)


class TimedEstimator:
    def __init__(self, est, clock: Clock):
        self.assess = clock.wrap("estimator (assess)", est.assess)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="insertion")
    ap.add_argument("--condition", default="same")
    ap.add_argument("--trials", type=int, default=3)
    ap.add_argument("--model", default=None, help="workspace with a trained model")
    args = ap.parse_args()

    spec = load_task(args.task)
    cfg = Config()
    if args.model:
        from taskverify.dataset import Workspace
        from taskverify.status import TaskStatusEstimator

        ws = Workspace(args.model)
        promp = ProMP.load(ws.models / "promp" / f"{spec.name}.npz")
        model = TaskStatusEstimator.load(ws.models)
    else:
        t = time.perf_counter()
        promp = truth_promp(spec)
        print(f"truth ProMP from scripted demos: {time.perf_counter() - t:.2f} s")
        model = None

    rows = {}
    with PyBulletWorld(spec, robot=True) as world:
        for mode in ("open", "closed"):
            clock = Clock()
            timed = TimedWorld(world, clock)
            oracle = OracleEstimator(world, pixel_noise=1.0, rng=0)
            est = TimedEstimator(model or oracle, clock)
            frames = clock.wrap(
                "render (both cameras)", oracle.frames if model is None else world.render
            )
            steps, trial_s, ok = 0, [], 0
            for i in range(args.trials):
                t = time.perf_counter()
                rec, _ = run_trial(
                    timed,
                    spec,
                    est,
                    frames,
                    promp,
                    cfg,
                    index=i,
                    condition=args.condition,
                    mode=mode,
                )
                trial_s.append(time.perf_counter() - t)
                steps += rec["steps"]
                ok += rec["success"]
            rows[mode] = (steps, trial_s, ok, clock.s)

    print(
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; "
        f"{args.task} ({args.condition}), {args.trials} trials, estimator: "
        f"{'model ' + args.model if args.model else 'oracle (1 px noise)'}"
    )
    for mode, (steps, trial_s, ok, parts) in rows.items():
        total = float(np.sum(trial_s))
        print(
            f"\n{mode} loop: {ok}/{args.trials} successes, {steps} steps, "
            f"{total / max(steps, 1) * 1000:.0f} ms per step, "
            f"{np.mean(trial_s):.2f} s per trial "
            f"(min {np.min(trial_s):.2f}, max {np.max(trial_s):.2f})"
        )
        known = sum(parts.values())
        for name, s in sorted(parts.items(), key=lambda kv: -kv[1]):
            print(
                f"  {name:28s} {s / max(steps, 1) * 1000:7.1f} ms per step"
                f"  {100 * s / total:5.1f} %"
            )
        rest = total - known
        print(
            f"  {'planning, bookkeeping':28s} {rest / max(steps, 1) * 1000:7.1f} ms per step"
            f"  {100 * rest / total:5.1f} %"
        )
    c, o = np.mean(rows["closed"][1]), np.mean(rows["open"][1])
    print(f"\nclosed / open loop time per trial: {c / o:.1f} x (set-up included in both)")


if __name__ == "__main__":
    main()
