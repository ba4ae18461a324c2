"""Shared pieces of the fuzz targets: how many examples, random JSON, mutations of a valid
document, byte-level damage, and the rule every target checks.

The rule: a loader given any input either returns, or raises a *documented* error, an
:class:`~taskverify.errors.InputError` whose message is one line and names the file. Any
other exception is a bug in taskverify, and Hypothesis reports the smallest input that
raises it.
"""

from __future__ import annotations

import copy
import json
import math
import os
from pathlib import Path
from typing import Any

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from taskverify.errors import InputError

from .counts import TRIED

# ``pytest --hypothesis-profile=fuzz`` (make fuzz) loads a profile of >= 1000 examples; the
# default suite runs a fixed small sample of each target.
FUZZ = settings.default.max_examples >= 1000
EXAMPLES = settings.default.max_examples if FUZZ else 30

fuzz_settings = settings(
    max_examples=EXAMPLES,
    deadline=None,
    derandomize=not FUZZ,  # the default suite is reproducible; make fuzz explores
    database=None,
    suppress_health_check=[
        HealthCheck.too_slow,
        HealthCheck.filter_too_much,
        HealthCheck.data_too_large,
        HealthCheck.function_scoped_fixture,
    ],
)


# ----------------------------------------------------------------------------- values
_scalars = (
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.integers(-3, 5000)
    | st.sampled_from([10**400, -(10**400), 1e300, -0.0, 5e-324])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=12)
    | st.sampled_from(["", "..", "../x", "/etc/passwd", "a/../../b", "learned", "object"])
)
json_values = st.recursive(
    _scalars,
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=20,
)
# TOML has no null; otherwise the same.
toml_values = st.recursive(
    _scalars.filter(lambda v: v is not None),
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5)
    ),
    max_leaves=20,
)


def _paths(doc: Any, prefix: tuple = ()) -> list[tuple]:
    """Every location inside a JSON-like value, the root included."""
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated(draw, doc: Any, values=json_values, max_edits: int = 3) -> Any:
    """``doc`` after 1 to ``max_edits`` random edits: a value replaced, a key or list item
    removed, an unknown key added, a list item duplicated, or a number nudged."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, max_edits))):
        path = draw(st.sampled_from(_paths(doc)))
        if not path:
            if draw(st.integers(0, 9)) == 0:
                doc = draw(values)
            continue
        parent = doc
        for k in path[:-1]:
            parent = parent[k]
        key = path[-1]
        op = draw(st.sampled_from(["replace", "replace", "delete", "add", "dup", "nudge"]))
        if op == "replace":
            parent[key] = draw(values)
        elif op == "delete":
            del parent[key]
        elif op == "add" and isinstance(parent, dict):
            parent[draw(st.text(max_size=6))] = draw(values)
        elif op == "dup" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        elif (
            op == "nudge"
            and isinstance(parent[key], int | float)
            and not isinstance(parent[key], bool)
        ):
            x = parent[key]
            big = x * 10**6 if isinstance(x, int) else x * 1e6
            step = 1 if isinstance(x, int) else 0.5
            parent[key] = draw(st.sampled_from([-x, 0, big, math.nan, math.inf, -1, x + step]))
    return doc


@st.composite
def damaged_bytes(draw, data: bytes) -> bytes:
    """``data`` truncated, with flipped bytes, with bytes inserted, or replaced entirely."""
    op = draw(st.sampled_from(["truncate", "flip", "insert", "random", "empty"]))
    if op == "truncate":
        return data[: draw(st.integers(0, max(0, len(data) - 1)))]
    if op == "flip":
        buf = bytearray(data)
        for _ in range(draw(st.integers(1, 8))):
            i = draw(st.integers(0, len(buf) - 1))
            buf[i] = draw(st.integers(0, 255))
        return bytes(buf)
    if op == "insert":
        i = draw(st.integers(0, len(data)))
        return data[:i] + draw(st.binary(min_size=1, max_size=64)) + data[i:]
    if op == "empty":
        return b""
    return draw(st.binary(max_size=512))


def dumps(doc: Any) -> str:
    """JSON text; NaN and inf are written as the non-standard tokens a careless tool writes."""
    return json.dumps(doc, allow_nan=True)


# ----------------------------------------------------------------------------- the rule
def check_documented(target: str, fn, *args, names: str | os.PathLike | None = None, **kw):
    """Call ``fn``; return its value, or None if it raised a documented InputError.

    ``names``: the file (or folder) the error message must name.
    """
    try:
        out = fn(*args, **kw)
    except InputError as exc:
        msg = str(exc)
        assert "\n" not in msg and msg.strip(), repr(msg)
        if names is not None:
            assert Path(names).name in msg, (msg, names)
        TRIED[(target, "refused")] += 1
        return None
    TRIED[(target, "ok")] += 1
    return out
