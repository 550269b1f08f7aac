"""The page's measuring click without a browser: dashboard/measure.py (pure)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dashboard.geometry import ground_hit
from dashboard.measure import MeasureError, Measurement


def test_two_clicks_give_the_distance_and_a_third_starts_again():
    m = Measurement().add(1.0, 2.0, "map")
    assert not m.complete and m.distance_m is None and m.label() == "" and len(m.segments()) == 0
    assert "A (1.000, 2.000) m" in m.markdown() and "second point" in m.markdown()
    m = m.add(4.0, -2.0, "map")
    assert m.complete and m.distance_m == pytest.approx(5.0)
    assert m.label() == "5.00 m" and m.midpoint() == pytest.approx((2.5, 0.0))
    np.testing.assert_allclose(m.segments(0.1), [[[1.0, 2.0, 0.1], [4.0, -2.0, 0.1]]])
    text = m.markdown()
    assert "distance 5.000 m" in text and "map frame" in text and "B (4.000, -2.000) m" in text
    third = m.add(0.5, 0.5, "map")
    assert third.points == ((0.5, 0.5),) and not third.complete


def test_a_point_of_another_frame_starts_a_new_measurement_and_says_which_frame():
    m = Measurement().add(1.0, 0.0, "map").add(1.0, 0.0, "car")
    assert m.points == ((1.0, 0.0),) and m.frame == "car"
    assert "car frame" in m.add(3.0, 0.0, "car").markdown()


@pytest.mark.parametrize("x, y, frame", [(math.nan, 0.0, "map"), (0.0, math.inf, "map"), (0.0, 0.0, "odom")])
def test_bad_points_are_refused_with_the_reason(x, y, frame):
    with pytest.raises(MeasureError, match="finite|frame"):
        Measurement().add(x, y, frame)


def test_a_click_ray_measures_on_the_ground_whatever_the_camera_height():
    """Two rays from a camera 14 m up, as the page's follow view sends them, meet the ground at
    the points they aim at; the distance is theirs."""
    eye = np.array([3.0, -1.0, 14.0])
    a, b = np.array([1.0, 1.0, 0.0]), np.array([-2.5, 3.0, 0.0])
    m = Measurement()
    for p in (a, b):
        hit = ground_hit(eye, (p - eye) / np.linalg.norm(p - eye))
        m = m.add(*hit, "map")
    assert m.distance_m == pytest.approx(float(np.linalg.norm(a - b)), abs=1e-9)
