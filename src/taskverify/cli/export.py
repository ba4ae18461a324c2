"""Write a model folder's detector and pose regressor as ONNX graphs.

The graphs go to MODEL_DIR/onnx; assess and the Python API then run them with onnxruntime
on the CPU (assess --backend onnx, or auto).
"""

from __future__ import annotations

import argparse

from taskverify.errors import InputError


def register(sub) -> None:
    p = sub.add_parser(
        "export", help="export a model folder for deployment (ONNX)", description=__doc__
    )
    p.add_argument("model_dir", metavar="MODEL_DIR", help="model folder written by train")
    p.add_argument(
        "--onnx", action="store_true", help="write ONNX graphs (required: the only format)"
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="then run onnxruntime and PyTorch on one frame and print how far apart they are",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.models.deploy import check_parity, export_onnx

    if not args.onnx:
        raise InputError("--onnx", "choose a format: --onnx is the one there is")
    out = export_onnx(args.model_dir)
    print(f"export: {out / 'detector.onnx'}, {out / 'regressor.onnx'}")
    if args.check:
        d = check_parity(args.model_dir)
        print(
            f"export: onnxruntime vs PyTorch on {d['detections']} detections: boxes within "
            f"{d['box_px']:.2g} px, positions {d['position_px']:.2g} px, "
            f"angles {d['theta_rad']:.2g} rad"
        )
    return 0
