import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from server.learning.refine import blend_weights, refine_trajectory
from server.robot import workbench as wb
from server.robot.kinematics import arm_fk, arm_limits, rest_posture


@settings(max_examples=20, deadline=None)
@given(
    placement=st.sampled_from([p for p in range(len(wb.PLACEMENTS)) if wb.PLACEMENTS[p][1] > 0]),
    miss=st.tuples(*[st.floats(-0.06, 0.06)] * 5),
    offset_mm=st.tuples(*[st.floats(-3, 3)] * 3),
)
def test_refinement_lands_on_the_mark_and_keeps_the_start(grasp_postures, placement, miss, offset_mm):
    """Whatever the generator's miss (to 0.06 rad a joint), the refined end puts the grasp point at
    mark + offset, the start is untouched and the result stays inside the limits."""
    generated = np.linspace(rest_posture("left"), grasp_postures["left"][placement] + np.array(miss), 25)
    offset = np.array(offset_mm) / 1000
    refined = refine_trajectory("left", generated, wb.PLACEMENTS[placement], offset)
    reached = arm_fk("left", refined[-1:])[0][0]
    # Within 2 mm: where a joint sits at its limit (ElbowRoll at placement 9), the limit-clipped
    # damped least squares can stop about a millimetre short.
    assert np.linalg.norm(reached - wb.mark_centre(wb.PLACEMENTS[placement]) - offset) < 2e-3
    np.testing.assert_array_equal(refined[0], generated[0])
    lower, upper = arm_limits("left")
    assert np.all((refined >= lower) & (refined <= upper))


def test_blend_weights_rise_smoothly_from_zero_to_one():
    w = blend_weights(25)
    assert w[0] == 0 and w[-1] == 1 and np.all(np.diff(w) >= 0)
    assert np.diff(w)[0] < np.diff(w)[12] > np.diff(w)[-1]  # no jump at either end
