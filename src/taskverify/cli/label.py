"""Say which frames of your own evaluation episode show the task done, so that evaluate
can score the success judgment on your recordings.

--success takes frame ranges, e.g. 14-19,25 (inclusive, the episode's frame indices), or
none; every other frame is marked not done. Written into the episode's episode.json
(truth.success of every frame).
"""

from __future__ import annotations

import argparse


def register(sub) -> None:
    p = sub.add_parser(
        "label", help="mark the frames of an episode that show the task done",
        description=__doc__,
    )  # fmt: skip
    p.add_argument("episode", metavar="EPISODE_DIR", help="an episode folder")
    p.add_argument(
        "--success", required=True, metavar="RANGES", help="done frames, e.g. 14-19,25, or none"
    )
    p.set_defaults(func=run)


def parse_ranges(text: str, n: int) -> set[int]:
    """Frame indices of ``"a-b,c"`` (inclusive) within ``range(n)``; ``"none"`` -> empty.

    Raises
    ------
    InputError
        Naming ``--success``.
    """
    from taskverify.errors import InputError

    if text.strip().lower() == "none":
        return set()
    out: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if sep else int(lo)
        except ValueError:
            raise InputError("--success", f"expected ranges like 14-19,25, got {part!r}") from None
        if not 0 <= a <= b < n:
            raise InputError("--success", f"{part.strip()} is not within frames 0 to {n - 1}")
        out.update(range(a, b + 1))
    return out


def run(args: argparse.Namespace) -> int:
    import json

    from taskverify.dataset import Episode, write_json

    ep = Episode.load(args.episode)
    done = parse_ranges(args.success, len(ep))
    doc = json.loads((ep.root / "episode.json").read_text(encoding="utf-8"))
    for i, fr in enumerate(doc["frames"]):
        truth = fr.get("truth") if isinstance(fr.get("truth"), dict) else {}
        fr["truth"] = {**truth, "success": i in done}
    write_json(ep.root / "episode.json", doc)
    print(f"label: {len(done)} of {len(ep)} frames done -> {ep.root / 'episode.json'}")
    return 0
