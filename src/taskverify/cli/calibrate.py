"""Calibrate your cameras from checkerboard views into DIR/recordings/TASK/cameras.json.

Each camera's folder holds its views of the board (sorted by name); the first of them (or
the one --world names) shows the board lying still, face up, where every camera sees it:
that view places all cameras in one world frame. --board-pose says where that board lies
in the frame you want the cameras in (the robot's base frame, for guidance): its origin
corner X,Y,Z in metres and its turn YAW about the vertical in degrees. Prints each
camera's RMS reprojection error and the views used. See docs/own-cameras.md.
"""

from __future__ import annotations

import argparse
import math

from taskverify.cli.common import camera_items, float_in, int_in


def _board_pose(text: str) -> tuple[float, float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4 or not all(math.isfinite(v) and abs(v) <= 1e4 for v in values):
        raise argparse.ArgumentTypeError(f"expected X,Y,Z,YAW (metres, degrees), got {text!r}")
    return values  # type: ignore[return-value]


def register(sub) -> None:
    from taskverify.calibration.solve import MIN_VIEWS

    p = sub.add_parser(
        "calibrate", help="calibrate your cameras from checkerboard views", description=__doc__
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument("--task", required=True, metavar="NAME", help="task name or .toml spec file")
    p.add_argument("--board", required=True, metavar="COLSxROWS",
                   help="inner corners, e.g. 9x6 (one count odd, one even)")  # fmt: skip
    p.add_argument("--square", required=True, type=float_in(1e-3, 1.0), metavar="METRES",
                   help="side of one square, metres")  # fmt: skip
    p.add_argument(
        "--images",
        action="append",
        required=True,
        metavar="CAMERA=IMG_DIR",
        help="a camera's folder of board views (repeatable, one per camera of the task)",
    )
    p.add_argument(
        "--world",
        action="append",
        default=[],
        metavar="CAMERA=IMAGE",
        help="a camera's view of the board lying still where all cameras see it "
        "(default: the first image of its folder by name)",
    )
    p.add_argument("--board-pose", type=_board_pose, default=(0.0, 0.0, 0.0, 0.0),
                   metavar="X,Y,Z,YAW",
                   help="the lying board's origin (metres) and yaw (degrees) in the world "
                   "frame (default 0,0,0,0: the board's own frame)")  # fmt: skip
    p.add_argument("--min-views", type=int_in(3, 1000), default=MIN_VIEWS, metavar="N",
                   help=f"fewest views with the whole board found, per camera "
                   f"(default {MIN_VIEWS})")  # fmt: skip
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.calibration import Board, calibrate_cameras
    from taskverify.dataset import Workspace
    from taskverify.dataset.cameras import write_cameras
    from taskverify.dataset.io import write_json
    from taskverify.errors import InputError

    ws = Workspace(args.dir)
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError(ws.root, "workspace path exists and is not a folder")
    spec = ws.task_spec(args.task)
    board = Board.parse(args.board, args.square)
    folders = camera_items(args.images, "--images")
    worlds = camera_items(args.world, "--world")
    names = [c.name for c in spec.cameras]
    if set(folders) != set(names):
        raise InputError(
            "--images", f"give one folder for each camera of task {spec.name}: {sorted(names)} "
            f"(got {sorted(folders)})",
        )  # fmt: skip
    rec = ws.recordings(spec.name)
    held = [k for k in ("demo", "success", "eval") if any(ws.episodes_dir(spec.name, k).glob("*"))]
    if held:
        raise InputError(
            rec,
            f"already holds {', '.join(held)} episodes made with its cameras.json; calibrate "
            "into a new workspace (episodes are undistorted with the calibration they were "
            "imported with)",
        )
    result = calibrate_cameras(folders, board, args.board_pose, worlds, args.min_views)
    for name, cal in result.items():
        x, y, z = cal.camera.center
        print(
            f"calibrate {name}: board found in {cal.found} of {cal.images} images, "
            f"{cal.views} views kept, RMS {cal.rms:.2f} px; "
            f"world view {cal.world_image.name} RMS {cal.world_rms:.2f} px; "
            f"camera at ({x:.3f}, {y:.3f}, {z:.3f}) m"
        )
    ws.check_spec(spec)
    ws.root.mkdir(parents=True, exist_ok=True)
    if not ws.manifest_path.exists():
        ws.create(seed=0)
    ws.keep_spec(spec)
    write_json(
        rec / "calibration.json",
        {
            "board": {"cols": board.cols, "rows": board.rows, "square": board.square},
            "board_pose": list(args.board_pose),
            "cameras": {n: c.to_dict() for n, c in result.items()},
        },
    )
    write_cameras(ws.cameras_json(spec.name), {n: c.camera for n, c in result.items()})
    print(f"calibrate: wrote {ws.cameras_json(spec.name)}")
    return 0
