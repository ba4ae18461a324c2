"""Write docs/results.md, and the results block of README.md, from measured files.

The numbers in the documentation are never typed by hand: this script renders them from

* ``docs/data/metrics.json``: ``evaluation/metrics.json`` of a ``make demo`` run (Tables
  I-III, robot guidance, stage times, ``assess`` time per frame);
* ``docs/data/verdicts.json``: the output of ``benchmarks/bench_verdicts.py`` (the success
  judgment over three training seeds on a validation set and three test sets);
* ``docs/data/about.json``: when and how each of the two was produced (date, version,
  machine, command).

After a new measurement, copy its file into ``docs/data/`` (and edit ``about.json``), then::

    python benchmarks/results_page.py            # rewrites docs/results.md and README.md
    python benchmarks/results_page.py --check    # exit 1 if either is out of date

``tests/test_docs.py`` runs the check, so a table cannot drift from its file.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
TASKS = ("insertion", "plier_strip", "toolbox")
JUDGMENTS = {"detector": "the paper's success class", "verifier": "the success verifier"}


def _bench_verdicts():
    spec = importlib.util.spec_from_file_location(
        "bench_verdicts", Path(__file__).with_name("bench_verdicts.py")
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(r) + " |" for r in rows
    ]


def _num(v, digits: int) -> str:
    return "–" if v is None else f"{v:.{digits}f}"


def readme_block(metrics: dict, verdicts: dict, about: dict) -> list[str]:
    """The README's summary: one row per task of Tables I-III and guidance beside the
    paper's, and the success judgment's near misses on the ``test_same`` set."""
    from taskverify.evaluation import paper

    rows = []
    for task in TASKS:
        f1 = metrics.get("success_f1", {}).get(task, {}).get("all")
        pos = metrics.get("position_error_px", {}).get(task, {}).get("all", {})
        rad = metrics.get("orientation_error_rad", {}).get(task, {}).get("all")
        p_f1 = paper.SUCCESS_F1.get(task, {}).get("all")
        p_pos = paper.POSITION_ERROR_PX.get(task, {}).get("all", {})
        p_rad = paper.ORIENTATION_ERROR_RAD.get(task, {}).get("all")
        guide = []
        for cond, g in sorted(metrics.get("guidance", {}).get(task, {}).items()):
            ref = paper.GUIDANCE.get(task, {}).get(cond)
            ref_s = f"{ref[0]}/{ref[1]}" if ref else "–"
            guide.append(f"`{cond}` {g['successes']}/{g['trials']} ({ref_s})")
        rows.append(
            [
                task,
                f"{_num(f1, 2)} ({_num(p_f1, 2)})",
                f"{_num(pos.get('regression'), 1)} ({_num(p_pos.get('regression'), 1)})",
                f"{_num(rad, 2)} ({_num(p_rad, 2)})",
                ", ".join(guide) or "–",
            ]
        )
    header = ["task", "success F1", "position px", "orientation rad", "guidance, closed loop"]
    demo = about["demo"]
    judged = JUDGMENTS.get(demo.get("success_source", "detector"), "the success class")
    lines = [
        f"Quick profile, `make demo` on {demo['machine']}, {demo['date']}; the paper's",
        "numbers in brackets. All frames (learned and novel instances), success judged by",
        f"{judged}; guidance in simulator trials, success by the simulator's truth.",
        "",
        *_table(header, rows),
        "",
    ]
    timing = metrics.get("timing_s", {})
    if timing:
        stages = ", ".join(f"{k} {v / 60:.1f}" for k, v in timing.items())
        wall = demo.get("wall_minutes")
        head = (
            f"From a fresh clone `make demo` took {wall:.0f} minutes, the install included; "
            "its stages"
            if wall
            else "The run's stages took"
        )
        lines += [f"{head} {sum(timing.values()) / 60:.0f} minutes ({stages}).", ""]
    rows = []
    for task in TASKS:
        cells = []
        for source in ("verifier", "detector"):
            r = verdicts["table"].get(f"test_same/{task}/all/{source}")
            f1 = r and r["f1"]
            near = r and r["near_miss_refused"]
            cells.append(
                "–"
                if not r
                else f"{f1[0]:.2f} ± {f1[1]:.2f}, {near:.0%}"
                if source == "verifier"
                else f"{f1[0]:.2f}, {near:.0%}"
            )
        rows.append([task, *cells])
    n = len(verdicts["seeds"])
    lines += [
        "Success judgment on a held-out test set (`test_same`): F1 and the share of near",
        "misses (hovering over, touching beside, or inserted short of the goal) refused;",
        f"the verifier over {n} training seeds (mean ± standard deviation):",
        "",
        *_table(["task", "success verifier", "paper's success class"], rows),
    ]
    return lines


def results_page(metrics: dict, verdicts: dict, about: dict) -> list[str]:
    """docs/results.md, whole."""
    from taskverify.evaluation.tables import tables

    demo, bench = about["demo"], about["verdicts"]
    lines = [
        "# Results",
        "",
        "<!-- Written by benchmarks/results_page.py from docs/data/; do not edit. -->",
        "",
        "Every number on this page is rendered from a file in [data/](data/) by",
        "`python benchmarks/results_page.py`; the test suite checks that the page matches",
        "its files. How the measurements are made: [method.md](method.md) (the pipeline),",
        "[design.md](design.md) §7 (the evaluation protocol).",
        "",
        "## Tables I-III, robot guidance, stage times",
        "",
        f"`{demo['command']}` on {demo['machine']}, {demo['date']}, version",
        f"{demo['version']}, quick profile ([data/metrics.json](data/metrics.json)). The",
        "evaluation set is the workspace's own held-out evaluation episodes (learned and",
        "novel instances); the paper's numbers in brackets. Positions and orientations are",
        "measured on the frames the estimator does not call a success. Guidance: closed-loop",
        "trials in the simulator with the calibration error of `guide`, success by the",
        "simulator's truth, open loop the same trials executed without looking.",
        "",
    ]
    for title, header, rows in tables(metrics):
        lines += [f"### {title}", "", *_table(header, rows), ""]
    per_frame = metrics.get("assess_s_per_frame", {}).get("all")
    if per_frame:
        lines += [
            f"`assess` during `evaluate`: {per_frame * 1000:.0f} ms per scene (all cameras).",
            "",
        ]
    lines += [
        "## Success verification",
        "",
        f"`{bench['command']}` on {bench['machine']}, {bench['date']}, version",
        f"{bench['version']} ([data/verdicts.json](data/verdicts.json)): the success",
        "verifier ([method.md](method.md#success-verification)) trained with each seed on",
        "the same data and detector, beside the paper's success class with its rules",
        '("detector", one network, so no spread). Sets: `val` (seed 101, `same`, 3',
        "episodes per instance: every choice was made here), `test_same` (seed 202, 5",
        "episodes), `test_background` (seed 303, other cloths, clutter and light, 3",
        "episodes), `test_camera` (seed 404, the cameras turned 2-4 degrees from their",
        "calibration, 3 episodes); the test sets were not used for any choice. Near misses",
        "refused: of the hover, touch and insert-not-at-depth frames, the share judged not",
        "success; holds: of the hold frames, the share judged success.",
        "",
        *_bench_verdicts().markdown(verdicts),
        "",
    ]
    return lines


def readme_text(readme: str, block: list[str]) -> str:
    """README.md with the text between its results markers replaced by ``block``."""
    head, sep, rest = readme.partition(BEGIN)
    _, sep2, tail = rest.partition(END)
    if not sep or not sep2:
        raise SystemExit(f"README.md: no {BEGIN} ... {END} block")
    return head + BEGIN + "\n" + "\n".join(block) + "\n" + END + tail


def render(root: Path = ROOT) -> dict[Path, str]:
    """{path: the text it should hold} for docs/results.md and README.md."""
    data = root / "docs" / "data"
    metrics, verdicts, about = (
        json.loads((data / f"{n}.json").read_text()) for n in ("metrics", "verdicts", "about")
    )
    readme = root / "README.md"
    return {
        root / "docs" / "results.md": "\n".join(results_page(metrics, verdicts, about)),
        readme: readme_text(readme.read_text(), readme_block(metrics, verdicts, about)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a page is out of date")
    args = ap.parse_args()
    stale = []
    for path, text in render().items():
        if path.read_text() != text:
            stale.append(path)
            if not args.check:
                path.write_text(text)
    if args.check and stale:
        print("out of date: " + ", ".join(str(p.relative_to(ROOT)) for p in stale))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
