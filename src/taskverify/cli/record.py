"""Record a task in the simulator into workspace DIR (made if new).

Demonstrations, success captures and evaluation episodes go under DIR/recordings/TASK; the
workspace remembers the profile and seed it was recorded with.

With --calibration it records instead what a user records to calibrate real cameras:
checkerboard views for every camera under DIR/calibration/TASK/CAMERA/ (the first,
000-world.png, the board lying on the table) and the simulator's true cameras in
DIR/calibration/TASK/truth.json, to try taskverify calibrate on.
"""

from __future__ import annotations

import argparse
import sys

from taskverify.cli.common import add_config_args, float_in, int_in


def register(sub) -> None:
    p = sub.add_parser(
        "record",
        help="record simulated demonstrations, success captures and evaluation episodes",
        description=__doc__,
    )
    p.add_argument("dir", metavar="DIR", help="workspace folder")
    p.add_argument(
        "--task", required=True, metavar="NAME", help="built-in task name or a .toml spec file"
    )
    p.add_argument(
        "--episodes",
        type=int_in(0, 1000),
        metavar="N",
        default=None,
        help="evaluation episodes per instance (default: the profile's)",
    )
    p.add_argument(
        "--condition",
        default=None,
        metavar="C",
        help="scene condition: same, background, novel or camera (default: the profile's, same)",
    )
    p.add_argument(
        "--backgrounds", metavar="IMG_DIR", help="folder of table-cloth images for the scenes"
    )
    g = p.add_argument_group("checkerboard views (--calibration)")
    g.add_argument("--calibration", action="store_true",
                   help="render checkerboard views for taskverify calibrate instead")  # fmt: skip
    g.add_argument("--board", default="9x6", metavar="COLSxROWS",
                   help="inner corners of the board (default 9x6)")  # fmt: skip
    g.add_argument("--square", type=float_in(0.005, 0.1), default=0.02, metavar="METRES",
                   help="side of a square (default 0.02)")  # fmt: skip
    g.add_argument("--views", type=int_in(1, 200), default=20, metavar="N",
                   help="views per camera besides the board on the table (default 20)")  # fmt: skip
    add_config_args(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.calibration:
        return _record_calibration(args)
    return _record(args)


def _record(args: argparse.Namespace) -> int:
    """Record the episodes; print a summary line."""
    import dataclasses

    from taskverify.cli.common import config_from_args
    from taskverify.dataset import Workspace
    from taskverify.errors import InputError
    from taskverify.stages import record
    from taskverify.world.record import check_backgrounds, check_recordable
    from taskverify.world.scene import check_condition  # the simulator is imported lazily

    cfg = config_from_args(args)
    ws = Workspace(args.dir)
    spec = ws.task_spec(args.task)  # the workspace's copy of a task it keeps
    condition = check_condition(args.condition or cfg.record.condition)
    backgrounds = check_backgrounds(args.backgrounds) if args.backgrounds else ()
    if args.episodes is not None:
        if args.episodes < 0:
            raise InputError("--episodes", f"expected a number >= 0, got {args.episodes}")
        rec = dataclasses.replace(cfg.record, eval_episodes_per_instance=int(args.episodes))
        cfg = dataclasses.replace(cfg, record=rec)
    check_recordable(spec, condition, backgrounds)
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError(ws.root, "workspace path exists and is not a folder")
    ws.create(profile=cfg.profile_name, seed=cfg.seed)
    summary = record.run(
        ws,
        [spec],
        cfg,
        sys.stderr.isatty(),
        condition=condition,
        backgrounds=backgrounds,
        log=print,
    )
    s = summary.details[spec.name]
    if s.recorded == 0:
        print(
            f"record {s.task} ({s.condition}): all {s.episodes} episodes already recorded "
            "with this config"
        )
    else:
        print(
            f"record {s.task} ({s.condition}): {s.recorded} episodes, {s.frames} frames in "
            f"{s.seconds:.1f} s ({s.frames_per_second:.1f} frames/s, "
            f"{s.bytes / 1e6:.1f} MB); {s.skipped} already done"
        )
    return 0


def _record_calibration(args: argparse.Namespace) -> int:
    from taskverify.calibration import Board
    from taskverify.cli.common import config_from_args
    from taskverify.dataset import Workspace
    from taskverify.errors import InputError
    from taskverify.tasks import require_simulator
    from taskverify.world.checkerboard import record_calibration

    for option in ("episodes", "condition", "backgrounds"):
        if getattr(args, option) is not None:
            raise InputError(f"--{option}", "not used with --calibration")
    cfg = config_from_args(args)
    ws = Workspace(args.dir)
    if ws.root.exists() and not ws.root.is_dir():
        raise InputError(ws.root, "workspace path exists and is not a folder")
    spec = ws.task_spec(args.task)
    require_simulator(spec, "record --calibration")
    board = Board.parse(args.board, args.square)
    r = record_calibration(ws, spec, board, views=args.views, seed=cfg.seed)
    x, y, z, yaw = r.board_pose
    images = " ".join(f"--images {c.name}={r.folder / c.name}" for c in spec.cameras)
    print(f"record {spec.name} (calibration): {r.views} views per camera -> {r.folder}")
    print(
        f"next: taskverify calibrate DIR --task {spec.name} --board {board.cols}x{board.rows} "
        f"--square {board.square:g} {images} --board-pose {x:.4f},{y:.4f},{z:.4f},{yaw:.3f}"
    )
    return 0
