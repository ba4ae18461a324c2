"""Property: a command refused for a bad setting changes no file.

Hypothesis draws ``--set SECTION.FIELD=VALUE`` options (a real field of every section, a
value of a random type and size); whenever the configuration refuses the value, running
``record``, ``synth``, ``train`` or ``guide`` with it must exit with code 2, one line on
stderr naming the field, and leave the workspace (a model, a trial file, an old data set)
byte-identical. Values the configuration accepts are not run (a run would take minutes).
"""

from __future__ import annotations

import dataclasses
import hashlib
import shutil
from pathlib import Path

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from taskverify.cli.main import main
from taskverify.config import Config, parse_set_options
from taskverify.errors import InputError

from .counts import TRIED
from .strategies import fuzz_settings

CFG = Config.profile("quick")
FIELDS = sorted(
    f"{sec.name}.{f.name}"
    for sec in dataclasses.fields(CFG)
    if dataclasses.is_dataclass(getattr(CFG, sec.name))
    for f in dataclasses.fields(getattr(CFG, sec.name))
)
VALUES = st.one_of(
    st.integers(min_value=-(10**25), max_value=10**25).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(lambda x: repr(x).replace("inf", "1e999")),
    st.sampled_from(["nan", "-0.0", "1e400", "true", "[]", "[1, 2]", "'x'", "''", "{a = 1}"]),
    st.text(alphabet="abc./-_: ", max_size=12).map(repr),
)


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture(scope="module")
def workspace(
    tmp_path_factory,
) -> Path:
    from taskverify.dataset import write_json
    from tests.untrained import write_tiny_episode, write_untrained_model

    root = tmp_path_factory.mktemp("refusals") / "ws"
    write_tiny_episode(root, kind="demo")
    write_untrained_model(root / "models")
    write_json(root / "synth" / "annotations.json", {"images": [], "annotations": []})
    trials = root / "guidance" / "insertion" / "same.jsonl"
    trials.parent.mkdir(parents=True)
    trials.write_text('{"trial": 0, "mode": "closed", "config_hash": "x"}\n')
    return root


@fuzz_settings
@given(
    field=st.sampled_from(FIELDS),
    value=VALUES,
    verb=st.sampled_from(["record", "synth", "train", "guide"]),
)
def test_a_refused_setting_changes_no_file(workspace, capsys, field, value, verb):
    setting = f"{field}={value}"
    try:
        CFG.with_overrides(parse_set_options([setting]))
    except InputError:
        pass
    else:
        assume(False)  # accepted: running it is not this test's business
    before = _tree(workspace)
    extra = ["--task", "insertion"] if verb in ("record", "guide") else []
    try:
        rc = main([verb, str(workspace), *extra, "--set", setting])
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    TRIED[(f"refused --set ({verb})", "refused")] += 1
    assert rc == 2, err
    assert len(err) == 1 and field in err[0] and "Traceback" not in err[0], err
    assert _tree(workspace) == before
    shutil.rmtree(workspace / ".report.partial", ignore_errors=True)
