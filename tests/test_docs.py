"""The README and docs/: links and file references resolve, the README stays a front page,
its Python example runs, and the results tables match the files they are rendered from."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
# a file named in backquotes under one of the repository's own folders
FILE_REF = re.compile(r"`((?:src|docs|benchmarks|tests|examples)/[\w./-]+)`")


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.M)}


def _links(page: Path):
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    yield from LINK.findall(text)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_resolves(page):
    bad = []
    for target in _links(page):
        if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
            continue
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        if not dest.exists():
            bad.append(f"{target}: no such file")
        elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
            bad.append(f"{target}: no heading #{anchor} in {dest.name}")
    assert not bad, f"{page.name}: " + "; ".join(bad)


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_file_reference_exists(page):
    missing = [
        ref
        for ref in FILE_REF.findall(page.read_text())
        if "<" not in ref and "*" not in ref and not (ROOT / ref.rstrip("/")).exists()
    ]
    assert not missing, f"{page.name} names files that do not exist: {missing}"


def test_the_readme_is_a_front_page():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) < 250
    assert not re.search(r"\b[0-9a-f]{7,40}\b", text.replace("docs/experiments", "")), (
        "a commit hash in README.md"
    )
    first_screen = "\n".join(text.splitlines()[:40])
    assert "make demo" in first_screen and "make test" in first_screen


def test_no_commit_hash_in_docs_outside_experiments():
    for page in sorted((ROOT / "docs").glob("*.md")):
        assert not re.search(r"\b[0-9a-f]{7}\b", page.read_text()), page.name


def test_the_results_tables_match_their_files():
    spec = importlib.util.spec_from_file_location(
        "results_page", ROOT / "benchmarks" / "results_page.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    stale = [p.name for p, text in mod.render(ROOT).items() if p.read_text() != text]
    assert not stale, f"run `python benchmarks/results_page.py`: {stale} out of date"


def test_the_readme_python_example_runs(tmp_path, capsys):
    from taskverify.dataset import write_image
    from tests.untrained import CAMS, H, W, write_untrained_model

    text = (ROOT / "README.md").read_text()
    code = re.search(r"## Python API\n\n```python\n(.*?)```", text, re.S).group(1)
    model_dir = re.search(r'TaskStatusEstimator\.load\("([^"]+)"\)', code).group(1)
    episode = re.search(r'ep = "([^"]+)"', code).group(1)
    frame = re.search(r'\{cam\}/(\d+\.\w+)"', code).group(1)
    write_untrained_model(tmp_path / "models")
    rng = np.random.default_rng(0)
    for cam in CAMS:
        write_image(tmp_path / "ep" / cam / frame, rng.integers(0, 255, (H, W, 3), np.uint8))
    code = code.replace(model_dir, str(tmp_path / "models")).replace(episode, str(tmp_path / "ep"))
    exec(compile(code, "README.md", "exec"), {})
    printed = capsys.readouterr().out
    assert re.match(r"(success|in_progress|unknown) ", printed), printed
