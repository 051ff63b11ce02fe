"""animator.calibration: camera pixels -> tank mm -> glass and display conventions."""

import math

import numpy as np
import pytest

from animator.calibration import Calibration, tank_bends_to_display, tank_heading_to_display
from animator.config import AnimatorConfig
from rig import body


def test_pixels_to_tank_to_glass():
    cal = Calibration(mm_per_px=0.5, origin_px=(10.0, 20.0), glass_mm=(100.0, 0.0), glass_angle=0.0)
    np.testing.assert_allclose(cal.px_to_tank([[10.0, 20.0], [30.0, 60.0]]), [[0.0, 0.0], [10.0, 20.0]])
    x, dist = cal.px_to_glass([410.0, 80.0])  # tank (200, 30)
    assert (x, dist) == pytest.approx((100.0, 30.0))


def test_rotated_glass():
    # glass along tank +y: the display's +x is tank +y and the tank side is tank -x
    cal = Calibration(glass_mm=(0.0, 0.0), glass_angle=math.pi / 2)
    x, dist = cal.tank_to_glass(np.array([-30.0, 50.0]))
    assert (x, dist) == pytest.approx((50.0, 30.0))
    np.testing.assert_allclose(cal.display_to_tank(50.0, 10.0), [10.0, 50.0], atol=1e-12)


def test_from_config_and_checks():
    cal = Calibration.from_config(AnimatorConfig(mm_per_px=0.2, origin_x_px=5, origin_y_px=6, glass_x_mm=1, glass_y_mm=2, glass_angle_rad=0.3))
    assert cal == Calibration(0.2, (5, 6), (1, 2), 0.3)
    with pytest.raises(ValueError, match="mm_per_px"):
        Calibration(mm_per_px=0.0)


@pytest.mark.parametrize("tank_heading, display_heading", [(0.0, 0.0), (-math.pi / 2, math.pi / 2), (math.pi / 2, -math.pi / 2), (math.pi, math.pi)])
def test_headings(tank_heading, display_heading):
    # glass at the top of the image, the live fish below it: swimming up the image (-y) is toward
    # the glass, i.e. away from the viewer on the display (+pi/2)
    cal = Calibration()
    assert tank_heading_to_display(cal, tank_heading) == pytest.approx(display_heading)


@pytest.mark.parametrize("glass_angle", [0.0, 0.4, -2.0])
def test_bends_carried_to_the_display_keep_the_body_shape(glass_angle):
    # a curved fish in the tank, measured in tank axes and, the same points, in display axes
    # (x along the glass, depth = minus the distance in front of it): the bends differ by the sign
    cal = Calibration(glass_mm=(20.0, -5.0), glass_angle=glass_angle)
    theta = 0.6 * np.linspace(0, 1, 21)
    tank = np.stack([-50 * np.sin(theta), -50 + 50 * np.cos(theta)], axis=1) + [30.0, 40.0]
    fr = body.bone_fractions(8)
    bends_tank = body.bends_from_bones(body.bone_angles_from_midline(tank, fr))
    x, dist = cal.tank_to_glass(tank)
    disp = np.stack([x, -dist], axis=1)
    bends_disp = body.bends_from_bones(body.bone_angles_from_midline(disp, fr))
    assert np.all(np.abs(bends_tank) > 0.05)
    np.testing.assert_allclose(tank_bends_to_display(bends_tank), bends_disp, atol=1e-9)
