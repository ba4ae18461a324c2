"""Fuzz targets of the file loaders: task specs, config files and ``--set`` options,
workspace / episode / cameras manifests, COCO annotation files, images, ProMP files and the
extraction outputs the later stages read.

Each gets damaged bytes of a valid file and valid documents with random edits, and must
return or raise a documented :class:`InputError` naming the file (see strategies.py).
"""

from __future__ import annotations

import json
import tomllib
from importlib import resources

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from taskverify.config import Config, parse_set_options
from taskverify.dataset import Episode, Workspace, read_cameras, read_coco, read_image
from taskverify.dataset.io import write_image
from taskverify.errors import InputError
from taskverify.tasks import load_task, parse_task

from .strategies import (
    check_documented,
    damaged_bytes,
    dumps,
    fuzz_settings,
    json_values,
    mutated,
    toml_values,
)

SPEC_TEXT = (resources.files("taskverify.tasks") / "insertion.toml").read_text()
SPEC_RAW = tomllib.loads(SPEC_TEXT)
CONFIG_TEXT = """profile = "quick"
seed = 3
[train]
detector_iterations = 10
detector_object_sizes = [16.0, 32.0]
[guide]
max_step_m = 0.02
workspace_min = [0.3, -0.4, 0.0]
[status]
success_threshold = 0.6
"""


# ----------------------------------------------------------------------------- task specs
@fuzz_settings
@given(data=st.data())
def test_spec_file_bytes(data, scratch):
    raw = SPEC_TEXT.encode()
    blob = data.draw(damaged_bytes(raw) | st.binary(max_size=200))
    p = scratch / "spec.toml"
    p.write_bytes(blob)
    check_documented("spec (bytes)", load_task, p, names=p)


@fuzz_settings
@given(doc=mutated(SPEC_RAW, toml_values, max_edits=4))
def test_spec_document(doc):
    spec = check_documented("spec (document)", parse_task, doc, "my.toml", names="my.toml")
    if spec is not None:  # an accepted spec is usable
        assert spec.instances and len(spec.cameras) >= 2
        # its text (what a workspace keeps of it) reads back as the same spec
        assert parse_task(tomllib.loads(spec.text), "my.toml") == spec


# ----------------------------------------------------------------------------- config
@fuzz_settings
@given(data=st.data())
def test_config_file(data, scratch):
    raw = tomllib.loads(CONFIG_TEXT)
    if data.draw(st.booleans()):
        blob = data.draw(damaged_bytes(CONFIG_TEXT.encode()))
    else:
        blob = _toml(data.draw(mutated(raw, toml_values))).encode()
    p = scratch / "cfg.toml"
    p.write_bytes(blob)
    cfg = check_documented("config file", Config.from_toml, p, names=p)
    if cfg is not None:
        _assert_finite_config(cfg)


@fuzz_settings
@given(
    items=st.lists(
        st.one_of(
            st.text(max_size=30),
            st.builds(
                lambda s, f, v: f"{s}.{f}={v}",
                st.sampled_from(["train", "guide", "record", "synth", "status", "x"]),
                st.sampled_from(
                    ["detector_iterations", "max_step_m", "workspace_min", "count", "seed", ""]
                ),
                st.sampled_from(["3", "-1", "nan", "inf", "-inf", "1e400", "[1, 2]", '"a"', "x"]),
            ),
        ),
        max_size=4,
    )
)
def test_set_options(items):
    def apply():
        return Config.profile("quick").with_overrides(parse_set_options(items))

    cfg = check_documented("--set options", apply)
    if cfg is not None:
        _assert_finite_config(cfg)


def _assert_finite_config(cfg: Config) -> None:
    """An accepted config holds no NaN or infinite number."""
    for section in cfg.to_dict().values():
        if isinstance(section, dict):
            for v in section.values():
                for x in v if isinstance(v, tuple | list) else [v]:
                    if isinstance(x, float):
                        assert np.isfinite(x), cfg


def _toml(doc) -> str:
    """A small TOML writer: top-level scalars, then one table per dict value."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return (
                "nan" if v != v else ("inf" if v == np.inf else "-inf" if v == -np.inf else repr(v))
            )
        if isinstance(v, str | int):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {val(x)}" for k, x in v.items()) + "}"
        raise TypeError(v)

    if not isinstance(doc, dict):
        return f"v = {val(doc)}\n"
    lines = [f"{json.dumps(k)} = {val(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(k)}]")
            lines += [f"{json.dumps(kk)} = {val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- workspace
@fuzz_settings
@given(data=st.data())
def test_workspace_manifest(data, scratch):
    good = {"version": 1, "profile": "quick", "seed": 0}
    p = scratch / "workspace.json"
    if data.draw(st.booleans()):
        p.write_bytes(data.draw(damaged_bytes(json.dumps(good).encode())))
    else:
        p.write_text(dumps(data.draw(mutated(good))))
    check_documented("workspace.json", Workspace(scratch).check, names=p)


@fuzz_settings
@given(data=st.data())
def test_episode_manifest(data, base_episode, scratch):
    import shutil

    ep_dir = scratch / "ep"
    if not ep_dir.exists():
        shutil.copytree(base_episode, ep_dir)
    good = json.loads((base_episode / "episode.json").read_text())
    p = ep_dir / "episode.json"
    if data.draw(st.integers(0, 3)) == 0:
        p.write_bytes(data.draw(damaged_bytes(json.dumps(good).encode())))
    else:
        p.write_text(dumps(data.draw(mutated(good, max_edits=4))))

    def load_and_read():
        ep = Episode.load(ep_dir)
        for i in range(len(ep)):  # an accepted manifest's frames can be read (or refused)
            for cam in ep.cameras:
                ep.image(i, cam)
                ep.mask(i, cam)
                ep.truth(i)
        return ep

    check_documented("episode.json", load_and_read)


@fuzz_settings
@given(data=st.data())
def test_cameras_json(data, base_episode, scratch):
    src = base_episode.parent.parent / "cameras.json"
    good = json.loads(src.read_text())
    p = scratch / "cameras.json"
    if data.draw(st.integers(0, 3)) == 0:
        p.write_bytes(data.draw(damaged_bytes(src.read_bytes())))
    else:
        p.write_text(dumps(data.draw(mutated(good, max_edits=3))))
    cams = check_documented("cameras.json", read_cameras, p, names=p)
    for cam in (cams or {}).values():  # accepted: a valid calibration
        assert np.all(np.isfinite(cam.K)) and np.all(np.isfinite(cam.t))
        np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-6)
        assert cam.width > 0 and cam.height > 0


# ----------------------------------------------------------------------------- COCO
@fuzz_settings
@given(data=st.data())
def test_coco_annotations(data, base_coco, scratch):
    from taskverify.models import CocoSamples

    good = json.loads(base_coco.read_text())
    p = scratch / "coco.json"
    if data.draw(st.integers(0, 3)) == 0:
        p.write_bytes(data.draw(damaged_bytes(base_coco.read_bytes()[:3000])))
    else:
        p.write_text(dumps(data.draw(mutated(good, max_edits=4))))
    check_documented("COCO (read_coco)", read_coco, p, names=p)

    def samples():
        s = CocoSamples(p, image_dir=base_coco.parent)
        for i in range(len(s)):
            sample = s[i]
            assert sample.boxes.shape == (len(sample.labels), 4)
        return s

    check_documented("COCO (CocoSamples)", samples)


# ----------------------------------------------------------------------------- images
_rng = np.random.default_rng(3)
_IMG = _rng.integers(0, 255, (24, 30, 3), dtype=np.uint8)


def _encoded(ext: str) -> bytes:
    import cv2

    ok, buf = cv2.imencode(ext, _IMG[..., ::-1])
    assert ok
    return buf.tobytes()


IMAGES = {ext: _encoded(ext) for ext in (".png", ".jpg", ".bmp", ".webp")}


@fuzz_settings
@given(ext=st.sampled_from(sorted(IMAGES)), data=st.data())
def test_image_bytes(ext, data, scratch):
    blob = data.draw(damaged_bytes(IMAGES[ext]))
    p = scratch / f"img{ext}"
    p.write_bytes(blob)
    img = check_documented("read_image", read_image, p, names=p)
    if img is not None:
        assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
        assert img.shape[0] > 0 and img.shape[1] > 0


# ----------------------------------------------------------------------------- ProMP file
@fuzz_settings
@given(data=st.data())
def test_promp_file(data, base_checkpoints, scratch):
    from taskverify.motion import ProMP

    root, _ = base_checkpoints
    good = (root / "promp" / "insertion.npz").read_bytes()
    p = scratch / "p.npz"
    if data.draw(st.booleans()):
        p.write_bytes(data.draw(damaged_bytes(good)))
    else:  # a well-formed .npz with edited arrays
        with np.load(root / "promp" / "insertion.npz") as z:
            arrays = {k: z[k] for k in z.files}
        key = data.draw(st.sampled_from(sorted(arrays)))
        choices = [np.nan, -1, 0, 10**6, "x", [1.0, 2.0], np.ones((2, 2)), arrays[key].reshape(-1)]
        arrays[key] = np.asarray(data.draw(st.sampled_from(choices)))
        if data.draw(st.booleans()):
            del arrays[key]
        with open(p, "wb") as f:
            np.savez(f, **arrays)
    promp = check_documented("ProMP .npz", ProMP.load, p, names=p)
    if promp is not None:
        assert np.all(np.isfinite(promp.mean(np.linspace(0, 1, 5))))


# ----------------------------------------------------------------------------- extraction
TRAJ = {
    "task": "insertion",
    "cameras": ["base", "side"],
    "demos": [
        {
            "episode": "ep-00",
            "instance": "red_square_peg",
            "frames": [
                {
                    "index": i,
                    "phase": i / 5,
                    "relative_position": [0.01 * i, 0.0, 0.05 - 0.01 * i],
                    "views": {
                        "base": {
                            "object": {"x": 10.0 + i, "y": 12.0, "theta": 0.1, "scale": 1.0},
                            "target": {"x": 20.0, "y": 22.0, "theta": 0.0, "lost": False},
                        }
                    },
                }
                for i in range(6)
            ],
        }
    ],
    "success": [{"frames": [{"views": {"base": {"center": [20.0, 21.0], "theta": 0.0}}}]}],
}


@fuzz_settings
@given(doc=st.one_of(mutated(TRAJ, max_edits=4), json_values))
def test_trajectories_json(doc, scratch):
    """The extraction's trajectories, as ``train`` reads them for the ProMP."""
    from taskverify.status.promp_fit import relative_trajectories

    p = scratch / "trajectories.json"
    p.write_text(dumps(doc))
    out = check_documented("trajectories.json", relative_trajectories, p, names=p)
    if out is not None:
        trajs, phases = out
        for t, k in zip(trajs, phases, strict=True):
            assert t.shape == (len(k), 3) and np.all(np.isfinite(t)) and np.all(np.isfinite(k))


def test_refusals_name_the_file(tmp_path):
    """A sanity check of the rule itself: a refused input names its file."""
    p = tmp_path / "w.png"
    write_image(p, _IMG)
    p.write_bytes(p.read_bytes()[:40])
    try:
        read_image(p)
    except InputError as exc:
        assert "w.png" in str(exc)
    else:
        raise AssertionError("a truncated PNG was accepted")
