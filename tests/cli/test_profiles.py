"""Which config a verb's options give: demo's quick default, evaluate's use of the config."""

import pytest

from taskverify.cli import demo, evaluate
from taskverify.cli.main import build_parser
from taskverify.errors import InputError


def parse(*argv):
    return build_parser().parse_args([str(a) for a in argv])


@pytest.mark.parametrize(
    "argv, profile",
    [
        ((), "quick"),
        (("--profile", "paper"), "paper"),
        (("--profile", "quick"), "quick"),
        (("--quick",), "quick"),  # the old spelling still works
        (("--quick", "--profile", "quick"), "quick"),
    ],
)
def test_demo_runs_the_quick_profile_by_default(argv, profile):
    assert demo.demo_config(parse("demo", *argv)).profile_name == profile


def test_demo_quick_conflicts_with_paper():
    with pytest.raises(InputError, match="--quick"):
        demo.demo_config(parse("demo", "--quick", "--profile", "paper"))


def test_demo_config_file_without_profile_is_quick(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[synth]\ncount = 7\n")
    cfg = demo.demo_config(parse("demo", "--config", f))
    assert cfg.profile_name == "quick" and cfg.synth.count == 7


@pytest.mark.parametrize(
    "argv, recorded, profile",
    [
        ((), {"profile": "paper"}, "paper"),  # the workspace's
        ((), {}, "quick"),  # a workspace.json that names none
        (("--profile", "quick"), {"profile": "paper"}, "quick"),
        (("--profile", "paper"), {"profile": "quick"}, "paper"),
    ],
)
def test_evaluate_profile(argv, recorded, profile):
    args = parse("evaluate", "ws", *argv)
    assert evaluate.evaluation_config(args, recorded).profile_name == profile


def test_evaluate_config_file(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[status]\ndetection_threshold = 0.4\n")
    args = parse("evaluate", "ws", "--config", f)
    cfg = evaluate.evaluation_config(args, {"profile": "paper"})
    assert cfg.profile_name == "paper"  # the file names no profile: the workspace's
    assert evaluate.estimator_options(args, cfg) == {"detection_threshold": 0.4}
    f.write_text('profile = "quick"\n')
    assert evaluate.evaluation_config(args, {"profile": "paper"}).profile_name == "quick"


def options(*argv):
    args = parse("evaluate", "ws", *argv)
    return evaluate.estimator_options(args, evaluate.evaluation_config(args, {}))


def test_evaluate_estimator_options():
    assert options() == {}  # the model folder's settings
    assert options("--set", "status.success_threshold=0.6") == {"success_threshold": 0.6}
    assert options("--set", "status.success_source=verifier") == {"success_source": "verifier"}
    assert options("--set", "status.success_source=verifier", "--success", "detector") == {
        "success_source": "detector"
    }
    assert options("--no-approach-gate") == {"approach_gate": False}
    assert options("--set", "train.detector_iterations=3") == {}  # not an estimator setting


def test_evaluate_bad_set_is_an_input_error():
    with pytest.raises(InputError, match="status.success_threshold"):
        options("--set", "status.success_threshold=high")
    with pytest.raises(InputError, match="status.nothing"):
        options("--set", "status.nothing=1")
