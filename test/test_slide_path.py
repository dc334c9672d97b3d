"""The slide path (fc_impedance/core/reference.py SlidePath3D): a stroke out and back along a direction, each way a
trapezoidal speed profile; velocity and acceleration against central differences of the position, the stroke's
ends and timing by hand, the trajectory parameters that build it."""

import math

import numpy as np
import pytest

from fc_impedance.core.builders import pose_reference_from_parameters, reference_from_parameters
from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.core.parameters import TRAJECTORY_SPECS, resolve_parameters
from fc_impedance.core.reference import SlidePath3D

DIRECTION = np.array([0.984807753012208, 0.0, -0.17364817766693033])


def path(**changes):
    values = dict(start=(0.5, 0.0, 0.4), direction=DIRECTION, distance=0.15, speed=0.05, acceleration=0.5,
                  start_time=2.5, hold=0.3)
    values.update(changes)
    return SlidePath3D(**values)


def test_the_stroke_times_and_ends_are_the_hand_derived_ones():
    slide = path()
    ramp = 0.05 / 0.5                      # 0.1 s to reach 5 cm/s, 2.5 mm on the way
    move = 2 * ramp + (0.15 - 2 * 0.5 * 0.5 * ramp ** 2) / 0.05
    assert slide.move_time == pytest.approx(move) == pytest.approx(3.1)
    assert slide.end_time == pytest.approx(2.5 + 2 * 3.1 + 0.3)
    np.testing.assert_allclose(slide(0.0)[0], (0.5, 0.0, 0.4))
    np.testing.assert_allclose(slide(2.5 + 3.1 + 0.1)[0], np.array([0.5, 0.0, 0.4]) + 0.15 * DIRECTION, atol=1e-15)
    np.testing.assert_allclose(slide(2.5 + 1.0)[1], 0.05 * DIRECTION, atol=1e-15)          # cruising out
    np.testing.assert_allclose(slide(2.5 + 3.1 + 0.3 + 1.0)[1], -0.05 * DIRECTION, atol=1e-15)  # and back
    np.testing.assert_allclose(slide(20.0)[0], (0.5, 0.0, 0.4), atol=1e-15)
    assert not slide.sliding(2.0) and slide.sliding(3.0) and not slide.sliding(2.5 + 3.1 + 0.2)


def test_velocity_and_acceleration_are_the_derivatives_of_the_position():
    slide, h = path(), 1e-6
    for t in np.linspace(2.45, 9.0, 301):
        if min(abs(t - edge) for edge in _edges(slide)) < 1e-4:
            continue  # the acceleration steps there (a trapezoid)
        before, here, after = slide(t - h), slide(t), slide(t + h)
        np.testing.assert_allclose((after[0] - before[0]) / (2 * h), here[1], atol=1e-9)
        np.testing.assert_allclose((after[1] - before[1]) / (2 * h), here[2], atol=1e-6)
    for t in np.linspace(0.0, 10.0, 101):  # the tuples are the arrays, bit for bit
        assert tuple(np.concatenate(slide(t)).tolist()) == sum(slide.tuples(t), ())


def _edges(slide):
    start, move, ramp, hold = slide.start_time, slide.move_time, slide._ramp, slide.hold
    back = start + move + hold
    return [start, start + ramp, start + move - ramp, start + move, back, back + ramp, back + move - ramp,
            back + move]


def test_a_short_stroke_is_a_triangle_that_never_exceeds_the_speed():
    slide = path(distance=0.001)
    speeds = [np.linalg.norm(slide(t)[1]) for t in np.linspace(2.5, 3.0, 501)]
    assert max(speeds) == pytest.approx(math.sqrt(0.001 * 0.5), rel=1e-2) and max(speeds) < 0.05
    np.testing.assert_allclose(slide(2.5 + slide.move_time)[0], np.array([0.5, 0.0, 0.4]) + 0.001 * DIRECTION)


@pytest.mark.parametrize('changes, reason', [(dict(direction=(0.0, 0.0, 0.0)), 'not be zero'),
                                             (dict(speed=0.0), 'speed_mps'), (dict(hold=-1.0), 'hold_s'),
                                             (dict(start=(0.5, 0.0)), 'shape')])
def test_bad_slides_are_refused(changes, reason):
    with pytest.raises(FcImpedanceError, match=reason):
        path(**changes)


def test_the_trajectory_parameters_build_it():
    params = resolve_parameters(TRAJECTORY_SPECS, {'kind': 'slide', 'center': [0.5, 0.0, 0.4],
                                                   'slide.start_s': 1.0}, 'trajectory')
    reference = pose_reference_from_parameters(params)
    assert isinstance(reference.path, SlidePath3D) and reference.path.distance == 0.15
    np.testing.assert_allclose(reference.sample_pose(1.0 + 1.0).velocity, (0.05, 0.0, 0.0))
    planar = reference_from_parameters(params)
    assert planar.sample_scalars(2.0) == (reference.path.tuples(2.0)[0][:2] + reference.path.tuples(2.0)[1][:2]
                                          + reference.path.tuples(2.0)[2][:2])
