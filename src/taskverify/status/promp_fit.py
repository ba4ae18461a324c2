"""The task's ProMP, learned from the demonstrations: the relative trajectories of
extraction's ``trajectories.json`` (:mod:`taskverify.extraction`) and the fit to those
that cover the whole task."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from taskverify.dataset import Workspace, read_json
from taskverify.errors import InputError
from taskverify.motion import ProMP
from taskverify.tasks import TaskSpec
from taskverify.types import is_finite_number as finite_number

MIN_DEMO_FRAMES = 5  # a demonstration with fewer triangulated frames is not used
COVER_PHASE = 0.1  # a demo covers the task if it is triangulated within this of k = 0 and 1


def relative_trajectories(
    trajectories_json: str | Path,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per learned demo: relative positions (T_i, 3) metres and their phases (T_i,).

    A frame without a relative position or phase (``null``) is skipped; anything else that
    is not the extraction's format (see :mod:`taskverify.extraction`) raises InputError.
    """
    path = Path(trajectories_json)
    doc = read_json(path)
    if not isinstance(doc, dict):
        raise InputError(path, "expected a JSON object")
    demos = doc.get("demos", [])
    if not isinstance(demos, list):
        raise InputError(path, "expected a list", "demos")
    trajs, phases = [], []
    for d, demo in enumerate(demos):
        frames = demo.get("frames", []) if isinstance(demo, dict) else None
        if not isinstance(frames, list):
            raise InputError(path, "expected an object with a list of frames", f"demos[{d}]")
        rows = []
        for f, fr in enumerate(frames):
            where = f"demos[{d}].frames[{f}]"
            if not isinstance(fr, dict):
                raise InputError(path, "expected an object", where)
            rel, ph = fr.get("relative_position"), fr.get("phase")
            if rel is None or ph is None:
                continue
            if not (finite_number(ph) and 0.0 <= ph <= 1.0):
                raise InputError(path, f"expected a number in [0, 1], got {ph!r}", f"{where}.phase")
            if not (isinstance(rel, list) and len(rel) == 3 and all(map(finite_number, rel))):
                raise InputError(
                    path, f"expected 3 finite numbers, got {rel!r}", f"{where}.relative_position"
                )
            rows.append((float(ph), [float(v) for v in rel]))
        if len(rows) < MIN_DEMO_FRAMES:
            continue
        ph = np.array([r[0] for r in rows], float)
        order = np.argsort(ph, kind="stable")
        trajs.append(np.array([r[1] for r in rows], float)[order])
        phases.append(ph[order])
    return trajs, phases


def covering(phases: Sequence[np.ndarray], margin: float = COVER_PHASE) -> list[int]:
    """Indices of the demonstrations triangulated from phase <= ``margin`` to >= 1 - margin."""
    return [i for i, k in enumerate(phases) if k[0] <= margin and k[-1] >= 1.0 - margin]


def fit_task_promp(ws: Workspace, spec: TaskSpec, n_basis: int = 12) -> ProMP:
    """The ProMP of the object's position relative to the target, from the demos.

    Only the demonstrations that are triangulated from start to end (:func:`covering`)
    are used when there are any: each is fitted by its own ridge regression, and one whose
    relative positions stop early (the object lost in a camera as it goes into its hole)
    leaves the weights of the basis functions beyond its last frame all but free; their
    extreme values then swing the mean far off the task (``docs/method.md``). Without any
    covering demonstration, all of them are used.

    Raises
    ------
    InputError
        ``trajectories.json`` missing or malformed, or no demonstration with
        ``MIN_DEMO_FRAMES`` triangulated frames.
    """
    path = ws.extraction(spec.name) / "trajectories.json"
    trajs, phases = relative_trajectories(path)
    if not trajs:
        raise InputError(
            path,
            f"no demonstration of {spec.name!r} has {MIN_DEMO_FRAMES} or "
            "more triangulated frames: cannot learn its trajectory",
        )
    keep = covering(phases) or list(range(len(trajs)))
    return ProMP(3, n_basis=n_basis).fit([trajs[i] for i in keep], [phases[i] for i in keep])
