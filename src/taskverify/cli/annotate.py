"""Mark the parts in a frame of your own recording: the label mask extraction learns from.

Frame 0 of each demonstration needs the object's and the target's mask in every camera, the
first frame of the first success capture of each instance the completed assembly's. Give
each part as a box X0,Y0,X1,Y1 around it (refined by OpenCV's GrabCut) or as a mask PNG of
your own (non-zero pixels are the part). The mask is written where extraction reads it, and
a preview with the parts outlined beside it (CAMERA/000000_annotation.png): look at it
before you extract.
"""

from __future__ import annotations

import argparse

from taskverify.cli.common import int_in


def register(sub) -> None:
    p = sub.add_parser(
        "annotate",
        help="mark the object and target in a frame (the model view)",
        description=__doc__,
    )
    p.add_argument("episode", metavar="EPISODE_DIR", help="an episode folder of your recording")
    p.add_argument("--camera", required=True, metavar="NAME", help="the camera whose frame to mark")
    p.add_argument("--object", metavar="BOX|MASK", help="the object: X0,Y0,X1,Y1 or a mask PNG")
    p.add_argument("--target", metavar="BOX|MASK", help="the target: X0,Y0,X1,Y1 or a mask PNG")
    p.add_argument(
        "--frame", type=int_in(0, 10**7), default=0, metavar="N", help="the frame (default 0)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from taskverify.extraction.annotate import annotate

    out = annotate(
        args.episode, args.camera, object=args.object, target=args.target, frame=args.frame
    )
    print(f"annotate: mask {out['mask']}, preview {out['preview']}")
    return 0
