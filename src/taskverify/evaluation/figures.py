"""The report's figures: detection and pose overlays on evaluation frames (the paper's
Fig. 8) and its most confident wrong verdicts, from ``evaluation/predictions.json``; the
demonstrated relative trajectories with the learned ProMP (Fig. 5a); the plan's updates
during one guided trial (Fig. 5b) and frames of that trial, from its trial record.

Each returns an RGB image (H, W, 3) uint8, or writes a matplotlib PNG; None or False when
the workspace has nothing to draw.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from taskverify.dataset import Episode, Workspace, read_image
from taskverify.dataset.io import safe_relpath
from taskverify.errors import InputError

ROLE_COLORS = {"object": (230, 60, 60), "target": (40, 140, 255), "success": (40, 200, 60)}


def overlay(
    image: np.ndarray, status: dict[str, Any], camera: str, truth: dict[str, Any] | None = None
) -> np.ndarray:
    """Detections (boxes), regressed centres and angles, and the true centre (white ring)."""
    import cv2

    out = image.copy()
    for det in status.get("detections", {}).get(camera, []):
        col = ROLE_COLORS.get(det["label"], (255, 255, 0))
        x0, y0, x1, y1 = (int(round(v)) for v in det["box"])
        cv2.rectangle(out, (x0, y0), (x1, y1), col, 1)
        cv2.putText(
            out,
            f"{det['label']} {det['score']:.2f}",
            (x0, max(9, y0 - 3)),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.33,
            col,
            1,
            cv2.LINE_AA,
        )
        pose = det.get("pose")
        if pose:
            cx, cy, th = pose["x"], pose["y"], pose["theta"]
            L = 0.4 * max(x1 - x0, y1 - y0)
            cv2.arrowedLine(
                out,
                (int(cx), int(cy)),
                (int(cx + L * math.cos(th)), int(cy + L * math.sin(th))),
                col,
                1,
                tipLength=0.25,
            )
            cv2.drawMarker(out, (int(round(cx)), int(round(cy))), col, cv2.MARKER_CROSS, 7, 1)
    if truth:
        o = truth.get("views", {}).get(camera, {}).get("object")
        if o and o.get("visible"):
            cv2.circle(out, (int(round(o["x"])), int(round(o["y"]))), 4, (255, 255, 255), 1)
    label = status.get("status", "")
    cv2.putText(
        out,
        f"{camera}: {label}",
        (4, 12),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.4,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
    return out


def overlay_figure(
    ws: Workspace, predictions: list[dict], task: str, per_split: int = 2
) -> np.ndarray | None:
    """Rows of (base, side) overlays: in-progress frames of learned and novel instances."""
    rows = []
    for split in ("learned", "novel"):
        cand = [
            p
            for p in predictions
            if p["task"] == task
            and p["split"] == split
            and p["status"] == "in_progress"
            and not p["truth_success"]
        ]
        step = max(1, len(cand) // max(1, per_split))
        for p in cand[::step][:per_split]:
            ep = _episode_of(ws, p)
            truth = ep.truth(p["frame"])
            rows.append(
                np.hstack([overlay(ep.image(p["frame"], c), p, c, truth) for c in ep.cameras])
            )
    return np.vstack(rows) if rows else None


def worst_verdicts(
    ws: Workspace, predictions: list[dict], task: str, n: int = 3
) -> np.ndarray | None:
    """Rows of (base, side) overlays: the ``n`` most confident false successes, then the
    ``n`` most confident false refusals (lowest success probability on a done frame)."""
    import cv2

    def prob(p):
        v = p.get("success_probability")
        return 0.0 if v is None else float(v)

    mine = [p for p in predictions if p["task"] == task]
    false_ok = sorted(
        (p for p in mine if p["status"] == "success" and not p["truth_success"]), key=prob
    )[::-1][:n]
    false_no = sorted(
        (p for p in mine if p["status"] != "success" and p["truth_success"]), key=prob
    )[:n]
    rows = []
    for kind, picks in (("false success", false_ok), ("false refusal", false_no)):
        for p in picks:
            ep = _episode_of(ws, p)
            truth = ep.truth(p["frame"])
            row = np.hstack([overlay(ep.image(p["frame"], c), p, c, truth) for c in ep.cameras])
            text = (
                f"{kind}: p = {prob(p):.2f}, {p.get('segment') or '?'}, "
                f"{ep.instance} frame {p['frame']}"
            )
            cv2.rectangle(row, (0, row.shape[0] - 18), (row.shape[1], row.shape[0]), (0, 0, 0), -1)
            cv2.putText(
                row,
                text,
                (4, row.shape[0] - 5),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.45,
                (255, 255, 255),
                1,
                cv2.LINE_AA,
            )
            rows.append(row)
    return np.vstack(rows) if rows else None


def trajectory_figure(ws: Workspace, task: str, path: Path) -> bool:
    """Demonstrated relative trajectories (x-z and y-z) with the learned ProMP's mean and
    2-sigma band, like the paper's Fig. 5a."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taskverify.motion import ProMP
    from taskverify.status.promp_fit import relative_trajectories

    traj_path = ws.extraction(task) / "trajectories.json"
    promp_path = ws.models / "promp" / f"{task}.npz"
    if not traj_path.is_file():
        return False
    trajs, _ = relative_trajectories(traj_path)
    if not trajs:
        return False
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.6))
    k = np.linspace(0, 1, 100)
    promp = ProMP.load(promp_path) if promp_path.is_file() else None
    for ax, dim, name in ((axes[0], 0, "x"), (axes[1], 1, "y")):
        for t in trajs:
            ax.plot(1e3 * t[:, dim], 1e3 * t[:, 2], color="0.6", lw=1)
        if promp is not None:
            m, s = promp.mean(k), promp.std(k)
            ax.plot(1e3 * m[:, dim], 1e3 * m[:, 2], color="C0", lw=2, label="ProMP mean")
            for sign, lab in ((-1, "±2 std"), (1, None)):
                ax.plot(
                    1e3 * (m[:, dim] + sign * 2 * s[:, dim]),
                    1e3 * m[:, 2],
                    "--",
                    color="C0",
                    lw=1,
                    label=lab,
                )
        ax.set_xlabel(f"object - target, {name} (mm)")
        ax.set_ylabel("object - target, z (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    _save_figure(fig, f"{task}: demonstrated trajectories relative to the target", path)
    return True


def _save_figure(fig, title: str, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def shown_trial(ws: Workspace, task: str) -> tuple[str, int, Path] | None:
    """The guided trial the report shows: the first ``guidance/<task>/<condition>-trialNN``
    folder (alphabetically) holding saved frames, as ``(condition, index, folder)``."""
    root = ws.root / "guidance" / task
    if not root.is_dir():
        return None
    for folder in sorted(p for p in root.glob("*-trial*") if p.is_dir()):
        cond, _, index = folder.name.rpartition("-trial")
        if cond and index.isdigit() and any(folder.glob("step-*.png")):
            return cond, int(index), folder
    return None


def plan_updates_figure(ws: Workspace, task: str, path: Path) -> str | None:
    """How the plan changed during one guided trial, per axis over the phase (Fig. 5b).

    The learned ProMP (mean, 2-sigma band), the plan after each step (the conditioned
    mean the controller recorded, light to dark), the observed relative positions at their
    phases and, where the record has them, the true ones. Returns the trial's name, or
    None when there is no such trial record with plans.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taskverify.control.guidance import PLAN_PHASES
    from taskverify.motion import ProMP

    record, name = _planned_trial(ws, task)
    if record is None:
        return None
    steps = record["records"]
    try:  # a record edited by hand into something else is left out of the report
        steps = [r for r in steps if isinstance(r, dict)]
        plans = [np.asarray(r["plan"], float) for r in steps if isinstance(r.get("plan"), list)]
        plans = [p for p in plans if p.shape == (len(PLAN_PHASES), 3)]
        truth = np.asarray(record.get("true_relative"), float)
        truth = truth if truth.shape == (len(steps), 3) else None
        obs = [
            (float(r["phase"]), np.asarray(r["relative_position"], float).reshape(3), i)
            for i, r in enumerate(steps)
            if r.get("observation") == "used"
            and r.get("phase") is not None
            and r.get("relative_position") is not None
        ]
    except (TypeError, ValueError, KeyError, AttributeError):
        return None
    if not plans:
        return None
    promp_path = ws.models / "promp" / f"{task}.npz"
    promp = ProMP.load(promp_path) if promp_path.is_file() else None
    k = np.linspace(0, 1, 100)
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4))
    cmap = plt.get_cmap("viridis")
    for dim, ax in enumerate(axes):
        if promp is not None:
            m, sd = promp.mean(k)[:, dim], promp.std(k)[:, dim]
            ax.fill_between(k, 1e3 * (m - 2 * sd), 1e3 * (m + 2 * sd), color="0.85")
            ax.plot(k, 1e3 * m, color="0.4", lw=1.5, label="learned ProMP")
        for n, p in enumerate(plans):
            frac = n / max(1, len(plans) - 1)
            label = "plan after each step" if n == len(plans) - 1 else None
            ax.plot(PLAN_PHASES, 1e3 * p[:, dim], color=cmap(0.9 * frac), lw=1, label=label)
        if obs:
            ph = np.array([o[0] for o in obs])
            seen = np.array([o[1][dim] for o in obs])
            ax.plot(ph, 1e3 * seen, "o", ms=4, color="C3", label="observed")
            if truth is not None:
                true = truth[[o[2] for o in obs], dim]
                ax.plot(ph, 1e3 * true, "x", ms=5, color="k", label="true")
        ax.set_xlabel("phase k")
        ax.set_ylabel(f"object - target, {'xyz'[dim]} (mm)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    _save_figure(fig, f"{task}: the plan during guided trial {name}", path)
    return name


def _planned_trial(ws: Workspace, task: str) -> tuple[dict | None, str | None]:
    """The closed-loop trial record the plan figure draws, and its name: the shown trial
    (:func:`shown_trial`) if it planned more than once, else the first trial (conditions
    alphabetically) that did."""
    from taskverify.control.trials import read_trials

    root = ws.root / "guidance" / task
    closed = {
        jsonl.stem: [r for r in read_trials(jsonl) if r.get("mode") == "closed"]
        for jsonl in (sorted(root.glob("*.jsonl")) if root.is_dir() else [])
    }
    shown = shown_trial(ws, task)
    order = [(shown[0], shown[1])] if shown is not None else []
    order += [(c, r.get("trial")) for c, rs in closed.items() for r in rs]
    for cond, index in order:
        found = [r for r in closed.get(cond, []) if r.get("trial") == index]
        steps = found[-1].get("records") if found else None
        if (
            isinstance(index, int)
            and isinstance(steps, list)
            and sum(isinstance(x, dict) and bool(x.get("plan")) for x in steps) > 1
        ):
            return found[-1], f"{cond}-trial{index:02d}"
    return None, None


def trial_strip(ws: Workspace, task: str, n: int = 6) -> tuple[str, np.ndarray] | None:
    """Up to ``n`` evenly spaced step frames of the shown guided trial of ``task``.

    Reads ``guidance/<task>/<condition>-trialNN/step-*.png`` (both cameras side by side, as
    the trial runner saves them, see :func:`shown_trial`); each is shown at half size with
    its step number. None when no trial frames were saved.
    """
    import cv2

    shown = shown_trial(ws, task)
    if shown is None:
        return None
    folder = shown[2]
    files = sorted(folder.glob("step-*.png"))
    pick = [files[int(i)] for i in np.unique(np.linspace(0, len(files) - 1, n).round())]
    tiles = []
    for f in pick:
        img = read_image(f)
        img = cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2), interpolation=cv2.INTER_AREA)
        cv2.putText(img, f.stem, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
        tiles.append(img)
    while len(tiles) % 2:
        tiles.append(np.zeros_like(tiles[0]))
    rows = [np.hstack(tiles[i : i + 2]) for i in range(0, len(tiles), 2)]
    return folder.name, np.vstack(rows)


def _episode_of(ws: Workspace, p: dict[str, Any]) -> Episode:
    """The evaluation episode a prediction names, its frame index checked against it."""
    path = ws.evaluation / "predictions.json"
    ep = Episode.load(safe_relpath(ws.root, p["episode"], path))
    if p["frame"] >= len(ep):
        raise InputError(
            path, f"frame {p['frame']} of an episode of {len(ep)} frames ({p['episode']})"
        )
    return ep
