import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from taskverify.errors import InputError
from taskverify.tasks import BUILTIN_TASKS, builtin_task_names, is_success, load_task, parse_task
from taskverify.tasks.success import goal_error
from taskverify.types import Pose3D


def raw_spec(name: str) -> dict:
    text = (resources.files("taskverify.tasks") / f"{name}.toml").read_text()
    return tomllib.loads(text)


def test_builtin_tasks_and_instance_counts():
    assert set(BUILTIN_TASKS) <= set(builtin_task_names())
    counts = {"insertion": (5, 2), "toolbox": (2, 1), "plier_strip": (3, 1)}
    for name, (learned, novel) in counts.items():
        spec = load_task(name)
        assert len(spec.instances_in("learned")) == learned
        assert len(spec.instances_in("novel")) == novel
        assert len(spec.cameras) >= 2
    assert load_task("toolbox").merged and load_task("toolbox").detector_classes == [
        "toolbox_part",
        "toolbox_closed",
    ]
    assert load_task("insertion").parameters["clearance"] <= 0.002


def test_user_file_accepted(tmp_path):
    p = tmp_path / "mine.toml"
    p.write_text(
        (resources.files("taskverify.tasks") / "insertion.toml")
        .read_text()
        .replace('name = "insertion"', 'name = "my_insertion"')
    )
    assert load_task(p).name == "my_insertion"
    assert load_task(str(p)).source == str(p)


@pytest.mark.parametrize(
    ("mutate", "field", "problem"),
    [
        (
            lambda d: d["instances"][2]["object"].update(size=[0.1, 0.2]),
            "instances[2].object.size",
            "3 positive numbers",
        ),
        (lambda d: d["instances"][0].update(split="train"), "instances[0].split", "learned"),
        (lambda d: d.pop("success"), "success", "missing"),
        (lambda d: d["parameters"].update(clearance=0.005), "parameters.clearance", "0.002"),
        (
            lambda d: d["instances"][1]["object"].update(shape="sphere"),
            "instances[1].object.shape",
            "unknown shape",
        ),
        (
            lambda d: d["instances"][1]["target"].update(colour=[1, 0, 0]),
            "instances[1].target.colour",
            "unknown key",
        ),
        (lambda d: d["cameras"].pop(), "cameras", "two"),
        (lambda d: d["classes"].update(success="peg"), "classes.success", "differ"),
        (lambda d: d["success"].update(angle=float("nan")), "success.angle", "finite"),
    ],
)
def test_malformed_spec_names_field(mutate, field, problem):
    d = raw_spec("insertion")
    mutate(d)
    with pytest.raises(InputError) as info:
        parse_task(d, "bad.toml")
    assert info.value.field == field
    assert problem in str(info.value) and str(info.value).startswith("bad.toml: ")


def test_invalid_toml_and_unknown_task(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text('name = "x"\n[classes\n')
    with pytest.raises(InputError, match="broken.toml: not valid TOML"):
        load_task(p)
    with pytest.raises(InputError, match="unknown task"):
        load_task("no_such_task")


def _pose(p, rpy=(0, 0, 0)):
    return Pose3D(np.asarray(p, float), Rotation.from_euler("xyz", rpy).as_quat())


def test_success_predicate_insertion():
    spec = load_task("insertion")
    square = spec.instance("red_square_peg")  # yaw symmetry 4
    target = _pose([0.6, 0.0, 0.0], (0, 0, 0.3))
    at_goal = _pose([0.6, 0.0, 0.0], (0, 0, 0.3))
    assert is_success(spec, square, at_goal, target)
    # A quarter turn is the same square peg; an eighth is not.
    assert is_success(spec, square, _pose([0.6, 0, 0], (0, 0, 0.3 + np.pi / 2)), target)
    assert not is_success(spec, square, _pose([0.6, 0, 0], (0, 0, 0.3 + np.pi / 4)), target)
    # Lateral offsets beyond the tolerance, hovering above, tilted: not done.
    assert not is_success(spec, square, _pose([0.6 + 0.005, 0, 0], (0, 0, 0.3)), target)
    assert not is_success(spec, square, _pose([0.6, 0, 0.03], (0, 0, 0.3)), target)
    assert not is_success(spec, square, _pose([0.6, 0, 0], (0.3, 0, 0.3)), target)
    err = goal_error(spec, square, _pose([0.602, 0.0, 0.004], (0, 0, 0.3)), target)
    assert err.lateral == pytest.approx(0.002) and err.depth == pytest.approx(0.004)
    # A round peg may have any yaw.
    rnd = spec.instance("blue_round_peg")
    assert is_success(spec, rnd, _pose([0.6, 0, 0], (0, 0, 1.0)), target)


def test_success_predicate_toolbox_needs_flip():
    spec = load_task("toolbox")
    inst = spec.instances[0]
    target = _pose([0.6, 0.1, 0.05])
    assert is_success(spec, inst, _pose([0.6, 0.1, 0.05], (np.pi, 0, 0)), target)
    assert not is_success(spec, inst, _pose([0.6, 0.1, 0.05]), target)


def test_every_shape_is_documented_in_the_formats_page():
    page = Path(__file__).resolve().parents[2] / "docs" / "formats.md"
    text = page.read_text()
    for shape in ("box", "cylinder", "hole_block", "tray", "plier", "strip"):
        assert f"`{shape}`" in text
