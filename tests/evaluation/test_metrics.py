import numpy as np
import pytest
from sklearn.metrics import f1_score as sk_f1

from taskverify.evaluation import (
    StatusEvaluator,
    confusion,
    f1_score,
    mean_angular_error,
    mean_position_error,
)
from taskverify.tasks import load_task
from taskverify.types import Detection, Pose2D, TaskStatus


def test_f1_hand_computed_and_against_sklearn():
    pred = [1, 1, 0, 0, 1, 0]
    truth = [1, 0, 0, 1, 1, 0]
    # tp = 2, fp = 1, fn = 1: F1 = 2 * 2 / (3 + 3)
    assert f1_score(pred, truth) == pytest.approx(4 / 6)
    assert confusion(pred, truth) == {"tp": 2, "fp": 1, "fn": 1, "tn": 2}
    rng = np.random.default_rng(0)
    for _ in range(50):
        p, t = rng.random(30) < rng.random(), rng.random(30) < rng.random()
        assert f1_score(p, t) == pytest.approx(sk_f1(t, p, zero_division=0.0))
    assert f1_score([0, 0], [0, 0], zero_division=1.0) == 1.0


def test_errors():
    assert mean_position_error([[0, 0], [3, 4]], [[0, 0], [0, 0]]) == pytest.approx(2.5)
    assert mean_angular_error([0.1, np.pi - 0.1], [0.0, 0.0], order=2) == pytest.approx(0.1)
    assert np.isnan(mean_position_error(np.zeros((0, 2)), np.zeros((0, 2))))
    with pytest.raises(ValueError):
        f1_score([1, 0], [1])


def test_evaluator_tables():
    spec = load_task("insertion")
    ev = StatusEvaluator({"insertion": spec})

    def truth(success, x=100.0, theta=0.2):
        view = {
            "object": {"x": x, "y": 50.0, "theta": theta, "visible": True, "visible_fraction": 1.0}
        }
        return {"success": success, "views": {"base": view}}

    def status(kind, x=None):
        if kind == "success":
            return TaskStatus("success", 0.9, "insertion")
        pose = Pose2D(x, 50.0, 0.25)
        det = Detection("insertion", "object", [x - 10, 40, x + 14, 60], 0.9, pose)
        return TaskStatus(
            "in_progress",
            0.8,
            "insertion",
            {"base": pose},
            {"base": pose},
            detections={"base": [det]},
        )

    ev.process("insertion", "learned", truth(False), status("in_progress", 103.0))
    ev.process("insertion", "learned", truth(True), status("success"))
    ev.process("insertion", "learned", truth(False), status("success"))  # false success
    ev.process("insertion", "novel", truth(True), status("in_progress", 90.0))  # missed success
    out = ev.evaluate()
    assert out["success_f1"]["insertion"]["learned"] == pytest.approx(2 / 3)
    assert out["success_f1"]["insertion"]["novel"] == 0.0
    assert out["success_f1"]["insertion"]["all"] == pytest.approx(2 * 1 / (2 + 2))
    pe = out["position_error_px"]["insertion"]["learned"]
    assert pe["regression"] == pytest.approx(3.0) and pe["detector"] == pytest.approx(5.0)
    assert out["orientation_error_rad"]["insertion"]["learned"] == pytest.approx(0.05)
    d = out["details"]["insertion"]["learned"]
    assert d["localised_fraction"] == pytest.approx(0.5)  # the false success localised nothing


def test_the_judgment_per_segment_auc_calibration_and_the_spread_over_models():
    from sklearn.metrics import roc_auc_score

    from taskverify.evaluation.protocol import spread

    spec = load_task("insertion")
    rng = np.random.default_rng(3)
    results = []
    for shift in (0.0, 0.1):
        ev = StatusEvaluator({"insertion": spec})
        ps, ts = [], []
        for i in range(40):
            done = i % 2 == 0
            p = float(np.clip(rng.normal(0.7 if done else 0.3, 0.2) + shift, 0, 1))
            seg = "hold" if done else ("hover" if i % 4 == 1 else "transit")
            kind = "success" if p >= 0.5 else "in_progress"
            status = TaskStatus(kind, p, "insertion", success_probability=p)
            ev.process("insertion", "learned", {"success": done, "views": {}}, status, seg)
            ps.append(p)
            ts.append(done)
        ev.process(  # nothing judged: counts as probability 0
            "insertion", "learned", {"success": False, "views": {}},
            TaskStatus("unknown", 0.0, "insertion"), "transit",
        )  # fmt: skip
        ps.append(0.0)
        ts.append(False)
        out = ev.evaluate()
        d = out["details"]["insertion"]["learned"]
        assert d["success_auc"] == pytest.approx(roc_auc_score(ts, ps))
        assert d["unjudged_fraction"] == pytest.approx(1 / 41)
        hover = d["segments"]["hover (not)"]
        assert hover["frames"] == 10
        assert hover["judged_success"] == pytest.approx(
            np.mean([p >= 0.5 for i, p in enumerate(ps[:40]) if i % 4 == 1])
        )
        results.append(out)
    s = spread(results)
    f1s = [r["success_f1"]["insertion"]["learned"] for r in results]
    cell = s["success_f1"]["insertion"]["learned"]
    assert cell["mean"] == pytest.approx(np.mean(f1s)) and cell["std"] == pytest.approx(np.std(f1s))
    assert s["segments"]["insertion"]["learned"]["hold (success)"]["values"] == [
        r["details"]["insertion"]["learned"]["segments"]["hold (success)"]["judged_success"]
        for r in results
    ]
