import numpy as np
import pytest

from server.learning.template import average_template, motion_span, resample
from server.sim.demonstrator import DEMO_RATE_HZ, kinesthetic_demo, varied_rest
from tests.learning.factories import example_arm


def test_resample_keeps_endpoints_and_shape():
    samples = np.cumsum(np.random.default_rng(0).normal(size=(137, 5)), axis=0)
    out = resample(samples, 25)
    assert out.shape == (25, 5)
    np.testing.assert_allclose(out[[0, -1]], samples[[0, -1]])


def test_template_from_demos_of_one_grasp(grasp_postures, scene):
    rng = np.random.default_rng(4)
    target = grasp_postures["left"][8]
    demos = [kinesthetic_demo(rng, "left", varied_rest(rng, "left"), target, scene) for _ in range(5)]
    first, last = motion_span(demos[0], DEMO_RATE_HZ)
    assert first > 0 and last < len(demos[0]) - 1  # the holds are trimmed
    template = average_template(demos, DEMO_RATE_HZ)
    assert template.mean.shape == (25, 5) and template.demo_count == 5
    np.testing.assert_allclose(template.mean[-1], target, atol=0.01)
    # Demos agree at the grasp and differ at their varied starts.
    assert template.spread[-1].max() < 0.01 < template.spread[0].max()


@pytest.mark.parametrize("method", ["mean", "dtw"])
def test_demos_at_different_rates_make_one_template_in_seconds(method):
    demos = example_arm("left").demos[:8]
    # Half of them as a 25 Hz recorder would have taken them: every other sample.
    mixed = [d[::2] if i % 2 else d for i, d in enumerate(demos)]
    rates = [25.0 if i % 2 else 50.0 for i in range(len(demos))]
    same = average_template(demos, 50.0, method=method)
    both = average_template(mixed, rates, method=method)
    # Trimming at 25 Hz can land one sample (40 ms) from where it lands at 50 Hz: that much apart.
    assert abs(both.duration_s - same.duration_s) < 0.05
    assert np.abs(both.mean - same.mean).max() < 0.04
    with pytest.raises(ValueError, match="8 demos but 3 rates"):
        average_template(demos, [50.0, 25.0, 50.0])
