"""The Python API from the package root, and that ``import taskverify`` stays light."""

import subprocess
import sys

import pytest

import taskverify


def test_contract_names_from_the_root():
    from taskverify import ProMP, TaskStatus, TaskStatusEstimator
    from taskverify.motion import ProMP as ProMP_
    from taskverify.status import TaskStatusEstimator as Estimator_
    from taskverify.types import TaskStatus as TaskStatus_

    assert TaskStatusEstimator is Estimator_ and TaskStatus is TaskStatus_ and ProMP is ProMP_


@pytest.mark.parametrize("name", taskverify.__all__)
def test_every_exported_name_resolves(name):
    assert getattr(taskverify, name) is not None
    assert name in dir(taskverify)


def test_all_lists_every_export():
    assert sorted(taskverify.__all__) == sorted(["__version__", *taskverify._EXPORTS])


def test_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no_such_thing"):
        taskverify.no_such_thing  # noqa: B018
    assert not hasattr(taskverify, "no_such_thing")


def test_version():
    assert isinstance(taskverify.__version__, str) and taskverify.__version__.count(".") >= 1


def run_python(code: str) -> str:
    r = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    return r.stdout.strip()


def test_import_is_light():
    """``import taskverify`` loads no numerical library; the estimator loads no torch."""
    code = (
        "import sys, taskverify\n"
        "print(sorted(m for m in ('numpy', 'scipy', 'torch') if m in sys.modules))\n"
        "from taskverify import TaskStatusEstimator, TaskStatus, ProMP\n"
        "print('torch' in sys.modules)\n"
    )
    assert run_python(code).splitlines() == ["[]", "False"]


def test_cli_help_does_not_import_torch():
    code = (
        "import sys, contextlib, io\n"
        "from taskverify.cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()):\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit:\n"
        "        pass\n"
        "    for verb in ('demo', 'evaluate', 'assess'):\n"
        "        try:\n"
        "            main([verb, '--help'])\n"
        "        except SystemExit:\n"
        "            pass\n"
        "print('torch' in sys.modules)\n"
    )
    assert run_python(code) == "False"
