"""The stream filter: it ignores a lone false frame, follows a lasting change, and its
metrics count what they say."""

import pytest

from taskverify.evaluation.metrics import stream_metrics
from taskverify.status.stream import SuccessFilter


def test_a_lone_confident_frame_is_not_a_success_but_a_lasting_one_is():
    f = SuccessFilter(switch=0.05, threshold=0.5, prior=0.05)
    claims = f.run([0.1, 0.1, 0.9, 0.1, 0.1, 0.9, 0.9, 0.9, 0.9])
    assert claims[2] is False  # one frame's claim against a not-done history
    assert claims[-1] is True  # several frames in a row
    # a done task survives one frame's doubt
    f.reset()
    done = f.run([0.9] * 6 + [0.1] + [0.9])
    assert done[5] and done[6] and done[7]


def test_unjudged_frames_drift_toward_even_odds_and_reset_forgets():
    f = SuccessFilter(switch=0.1, prior=0.05)
    for _ in range(200):
        f.update(None)
    assert f.posterior == pytest.approx(0.5, abs=1e-6)
    f.reset()
    assert f.posterior == 0.05
    with pytest.raises(ValueError):
        SuccessFilter(switch=0.0)


def test_stream_metrics_count_delays_misses_and_false_calls():
    eps = [
        # done from frame 3; claimed from frame 4 (delay 1); one false call at frame 1
        ([0.1, 0.9, 0.1, 0.2, 0.8, 0.9], [False, False, False, True, True, True]),
        # done from frame 2 and never claimed
        ([0.1, 0.1, 0.2, 0.3], [False, False, True, True]),
    ]
    m = stream_metrics(eps)
    assert m["delay_frames"] == 1.0
    assert m["missed_fraction"] == 0.5
    assert m["false_calls_per_episode"] == 0.5
    # tp 2 (frames 4, 5), fp 1, fn 1 + 2
    assert m["f1"] == pytest.approx(2 * 2 / (3 + 5))
