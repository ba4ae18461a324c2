"""Check task specs, cameras.json files, episodes, COCO annotation files and workspaces.

Prints a one-line summary of each path, or says what is wrong with the first bad one
(exit code 2).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from taskverify.dataset import Episode, read_cameras, read_coco, read_json
from taskverify.errors import InputError
from taskverify.tasks import TaskSpec, load_task, simulator_gaps


def register(sub) -> None:
    p = sub.add_parser(
        "validate",
        help="check task specs, cameras.json, episodes, COCO annotation files or workspaces",
        description=__doc__,
    )
    p.add_argument(
        "paths",
        nargs="+",
        metavar="PATH",
        help="a .toml task spec, cameras.json, an episode folder or episode.json, a COCO "
        "annotation file, or a workspace folder",
    )
    p.set_defaults(func=run)


def check_parts(spec: TaskSpec) -> str:
    """Build the parts of a spec with the simulator fields (a hole leaves a wall, ...);
    returns what a spec without them is for, else ``""``."""
    from taskverify.world.shapes import check_buildable

    gaps = simulator_gaps(spec)
    if gaps:
        return f"; for your own cameras, not the simulator ({gaps[0][1]})"
    check_buildable(spec)
    return ""


def validate_path(path: Path) -> str:
    """Validate one file or folder by its kind; returns a summary, raises InputError."""
    if path.is_dir():
        if (path / "episode.json").is_file():
            ep = Episode.load(path)
            return f"episode {ep.task}/{ep.instance} ({ep.kind}), {len(ep)} frames"
        if (path / "workspace.json").is_file():
            from taskverify.dataset.check import check_workspace

            result = check_workspace(path)
            for folder in (path / "tasks", path / "models" / "tasks"):  # the kept specs
                for spec in sorted(folder.glob("*.toml")):
                    check_parts(load_task(spec))
            return result.summary()
        raise InputError(
            path, "folder is neither an episode nor a workspace (no episode.json or workspace.json)"
        )
    if not path.exists():
        raise InputError(path, "not found")
    if path.suffix == ".toml":
        spec = load_task(path)
        use = check_parts(spec)
        return f"task spec {spec.name!r}, {len(spec.instances)} instances{use}"
    if path.name == "cameras.json":
        cams = read_cameras(path)
        return f"cameras {sorted(cams)}"
    if path.name == "episode.json":
        return validate_path(path.parent)
    doc = read_json(path)
    if isinstance(doc, dict) and "annotations" in doc:
        coco = read_coco(path)
        return f"COCO: {len(coco['images'])} images, {len(coco['annotations'])} annotations"
    raise InputError(
        path,
        "unknown kind of file (expected a .toml spec, cameras.json, "
        "episode.json or a COCO annotation file)",
    )


def run(args: argparse.Namespace) -> int:
    for p in args.paths:
        print(f"{p}: ok: {validate_path(Path(p))}")
    return 0
