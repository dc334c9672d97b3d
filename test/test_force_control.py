"""The force loop (fc_impedance/core/force_control.py) against a surface model derived by hand.

The model: the law holds the tool at its equilibrium x_eq = x_ref + d along the axis (quasi-static), the surface at w
pushes back as a spring of the law's own contact stiffness k (rigid surface, at rest: force_control's docstring), so
f = k max(0, d - w). The loop's Euler step d+ = d + T w_f (f_t - f) / k then gives, in contact and unsaturated,
f+ = f + w_f T (f_t - f): the force approaches the set-point geometrically with ratio 1 - w_f T, in closed form.
"""

import math

import numpy as np
import pytest

from fc_impedance.core.errors import ConfigurationError, ForceControlError
from fc_impedance.core.force_control import ForceControlSettings, ForceLoop, parse_target_schedule
from fc_impedance.core.reference import PoseSample
from fc_impedance.core.task_space import TaskSpace

PERIOD = 1e-3
K = 2000.0          # the law's contact stiffness along the axis (N/m)
SETTINGS = dict(frame='base', selection=(False, False, True), target=(0.0, 0.0, 10.0), approach_speed=0.02,
                max_speed=0.1, max_deviation=0.05, max_force=50.0, bandwidth_hz=4.0, contact_force=1.0)
REFERENCE = PoseSample((0.5, 0.0, 0.4), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def make_loop(**changes):
    loop = ForceLoop(ForceControlSettings(**{**SETTINGS, **changes}), PERIOD)
    loop.start()
    loop.stiffness = np.array([K, K, K])
    return loop


def spring_force(d, surface, k=K):
    """The force (base frame) of the surface at ``surface`` m past /reference along z on an equilibrium shifted by d."""
    return np.array([0.0, 0.0, k * max(0.0, d - surface)])


def run(loop, surface, steps, k=K, start=0):
    """Steps of the loop on the spring surface; (shift along z, force along z) after each."""
    shifts, forces = [], []
    for step in range(start, start + steps):
        loop.shape(REFERENCE)
        force = spring_force(loop.shift[2], surface(step) if callable(surface) else surface, k)
        loop.advance(step * PERIOD, force)
        shifts.append(loop.shift[2])
        forces.append(k * max(0.0, loop.shift[2] - (surface(step) if callable(surface) else surface)))
    return np.array(shifts), np.array(forces)


# ---- the closed loop against the spring surface ---------------------------------------------------------------

def test_without_contact_the_equilibrium_advances_at_the_approach_speed():
    loop = make_loop()
    shifts, _ = run(loop, surface=1.0, steps=500)
    # the first step integrates one period, each later one the time since the previous step: exactly v T per step
    np.testing.assert_allclose(shifts, 0.02 * PERIOD * np.arange(1, 501), rtol=1e-12)
    assert loop.phase == 'seeking' and not loop.contact[2]


def test_in_contact_the_force_approaches_the_set_point_as_the_closed_form():
    loop = make_loop(max_speed=10.0)
    surface = 0.004
    seek = math.ceil((surface + 1.0 / K) / (0.02 * PERIOD))  # steps until the force reaches the contact force
    shifts, forces = run(loop, surface, seek + 2000)
    first = int(np.argmax(forces >= 1.0))
    assert loop.phase == 'pressing'
    ratio = 1.0 - 2.0 * math.pi * 4.0 * PERIOD
    # f+ = f + w T (f_t - f) from the first step in contact (unsaturated: w (f_t - f) / k < max_speed)
    expected = 10.0 - (10.0 - forces[first]) * ratio ** np.arange(0, len(forces) - first)
    np.testing.assert_allclose(forces[first:], expected, rtol=1e-9, atol=1e-9)
    assert forces[-1] == pytest.approx(10.0, abs=1e-9)       # no steady error
    assert forces.max() <= 10.0 + 1e-9                        # no overshoot of its own
    # the time constant is 1 / w_f (to the period): 63 % of the way after it
    reach = int(np.argmax(forces[first:] >= 10.0 - 0.368 * (10.0 - forces[first])))
    assert reach * PERIOD == pytest.approx(1.0 / (2.0 * math.pi * 4.0), abs=PERIOD)


def test_a_loop_that_ignored_the_contact_stiffness_would_fail_the_time_constant_check():
    """The check above is not blind: with the gain not divided by the real stiffness (a loop that assumed k = K
    against a surface 3 K stiff) the force settles three times faster than 1 / w_f."""
    loop = make_loop(max_speed=10.0)
    _, forces = run(loop, 0.004, 4000, k=3.0 * K)
    first = int(np.argmax(forces >= 1.0))
    reach = int(np.argmax(forces[first:] >= 10.0 - 0.368 * (10.0 - forces[first])))
    assert abs(reach * PERIOD - 1.0 / (2.0 * math.pi * 4.0)) > 10 * PERIOD


def test_in_contact_the_speed_is_limited_by_max_speed():
    loop = make_loop(max_speed=0.03, bandwidth_hz=40.0)
    _, forces = run(loop, 0.0, 2000)
    shifts = []
    for step in range(2000, 2100):  # a set-point step: the shift moves at the limit, not at w (f_t - f) / k
        loop.set_target((0.0, 0.0, 40.0))
        before = loop.shift[2]
        loop.advance(step * PERIOD, spring_force(before, 0.0))
        shifts.append(loop.shift[2] - before)
    assert forces[-1] == pytest.approx(10.0, abs=1e-6)
    np.testing.assert_allclose(shifts[:10], 0.03 * PERIOD, rtol=1e-12)


def test_where_the_surface_ends_the_equilibrium_stops_at_the_deviation_limit_and_holds():
    loop = make_loop()
    # pressing on the surface, then it ends (falls away beyond the deviation limit)
    shifts, forces = run(loop, lambda step: 0.01 if step < 1500 else 1.0, 6000)
    assert forces[1400] == pytest.approx(10.0, rel=1e-3)
    assert shifts.max() == pytest.approx(0.05, abs=1e-15) and np.all(shifts <= 0.05)
    assert loop.phase == 'at_limit' and loop.at_limit and loop.limit_hits > 0
    # after the contact was lost it returned to the approach speed: 0.05 - (0.01 + 10 / K) at 0.02 m/s
    assert int(np.argmax(shifts >= 0.05)) - 1500 == pytest.approx((0.05 - 0.015) / 0.02 / PERIOD, abs=3)
    held = loop.shift.copy()
    run(loop, 1.0, 1000, start=6000)
    np.testing.assert_array_equal(loop.shift, held)


def test_the_limit_does_not_wind_up_the_loop_leaves_it_at_the_first_step_the_error_turns():
    loop = make_loop()
    run(loop, 1.0, 4000)                         # no surface: at the limit, 4000 steps of error integrated away
    assert loop.shift[2] == 0.05
    # a surface appears where the force at the limit exceeds the set-point: the very next step retreats
    before = loop.shift[2]
    loop.advance(4000 * PERIOD, spring_force(before, 0.05 - 20.0 / K))
    assert loop.shift[2] < before and not loop.at_limit


def test_it_never_runs_away_whatever_force_it_is_fed():
    generator = np.random.default_rng(7)
    loop = make_loop()
    for step in range(20000):
        loop.shape(REFERENCE)
        loop.advance(step * PERIOD, generator.normal(0.0, 30.0, 3))
        assert abs(loop.shift[2]) <= 0.05
    np.testing.assert_array_equal(loop.shift[:2], 0.0)  # the axes not selected never move


def test_without_a_force_the_equilibrium_holds_and_says_so():
    loop = make_loop()
    run(loop, 0.01, 2000)
    held = loop.shift.copy()
    for step in range(2000, 2100):
        loop.advance(step * PERIOD, None)
    np.testing.assert_array_equal(loop.shift, held)
    assert loop.phase == 'no_force'
    run(loop, 0.01, 10, start=2100)
    assert loop.phase == 'pressing'


def test_start_is_bump_free_and_stop_returns_to_the_reference_at_the_approach_speed():
    loop = ForceLoop(ForceControlSettings(**SETTINGS), PERIOD)
    assert loop.shape(REFERENCE).vectors == REFERENCE.vectors  # off: nothing moves
    loop.start()
    loop.stiffness = np.array([K, K, K])
    assert loop.shape(REFERENCE).vectors[0] == REFERENCE.vectors[0]  # the first shaped step is /reference itself
    run(loop, 0.01, 3000)
    pressed = loop.shift[2]
    loop.stop()
    assert loop.phase == 'releasing'
    steps = 0
    while loop.engaged:
        before = loop.shift[2]
        loop.advance((3000 + steps) * PERIOD, spring_force(before, 0.01))
        assert 0.0 <= before - loop.shift[2] <= 0.02 * PERIOD + 1e-15
        steps += 1
    assert abs(steps - pressed / (0.02 * PERIOD)) <= 1.0 + 1e-6 and loop.phase == 'off'  # the last step: the remainder
    np.testing.assert_array_equal(loop.shift, 0.0)


def test_shape_moves_the_position_along_the_frame_axes_only():
    loop = make_loop(frame='tool')
    loop.shift[:] = (0.0, 0.0, 0.01)
    tilted = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # the tool pointing down
    shaped = loop.shape(PoseSample((0.5, 0.0, 0.4), (0.1, 0.2, 0.3), (1.0, 2.0, 3.0), tilted))
    np.testing.assert_allclose(shaped.vectors[0], (0.5, 0.0, 0.39), atol=1e-15)
    assert shaped.vectors[1:] == ((0.1, 0.2, 0.3), (1.0, 2.0, 3.0)) and shaped.rotation is tilted
    np.testing.assert_allclose(loop.base_target(), (0.0, 0.0, -10.0))


# ---- bad input -------------------------------------------------------------------------------------------------

@pytest.mark.parametrize('values, reason', [
    ((0.0, 0.0, math.nan), 'finite'), ((0.0, 0.0, math.inf), 'finite'), ((1.0, 0.0, 10.0), 'along x'),
    ((0.0, 0.0, 51.0), 'exceeds'), ((0.0, 10.0), '3 numbers'), ('ten', '3 numbers')])
def test_a_bad_target_is_refused_with_its_reason_and_changes_nothing(values, reason):
    loop = make_loop()
    with pytest.raises(ForceControlError, match=reason):
        loop.set_target(values)
    assert loop.target.tolist() == [0.0, 0.0, 10.0]


@pytest.mark.parametrize('changes, reason', [
    (dict(selection=(False, False, False)), 'no axis'), (dict(frame='world'), 'frame'),
    (dict(approach_speed=0.0), 'approach_speed'), (dict(max_speed=0.01), 'at least the approach'),
    (dict(target=(0.0, 0.0, 60.0)), 'exceeds'), (dict(contact_force=60.0), 'below max_force'),
    (dict(bandwidth_hz=math.nan), 'bandwidth')])
def test_bad_settings_are_refused(changes, reason):
    with pytest.raises(ConfigurationError, match=reason):
        ForceControlSettings(**{**SETTINGS, **changes})


def test_settings_the_task_cannot_carry_are_refused():
    settings = ForceControlSettings(**SETTINGS)
    with pytest.raises(ConfigurationError, match="task 'planar_xy' has only"):
        settings.check_task(TaskSpace('planar_xy'), 1000.0)
    with pytest.raises(ConfigurationError, match='needs task pose'):
        ForceControlSettings(**{**SETTINGS, 'frame': 'tool'}).check_task(TaskSpace('position'), 1000.0)
    with pytest.raises(ConfigurationError, match='below 1/20'):
        settings.check_task(TaskSpace('pose'), 50.0)
    settings.check_task(TaskSpace('position'), 1000.0)


def test_start_and_stop_refuse_what_they_cannot_do():
    loop = make_loop()
    with pytest.raises(ForceControlError, match='already on'):
        loop.start()
    loop.stop()
    with pytest.raises(ForceControlError, match='already stopping'):
        loop.stop()
    loop.reset()
    with pytest.raises(ForceControlError, match='is off'):
        loop.stop()


def test_the_schedule_reads_time_and_forces_and_refuses_malformed_entries():
    assert parse_target_schedule(['']) == ()
    assert parse_target_schedule(['4.5: 0 0 15', '1: 0, 0, 5']) == ((1.0, (0.0, 0.0, 5.0)), (4.5, (0.0, 0.0, 15.0)))
    for entry in ('4.5 0 0 15', '4.5: 0 0', 'x: 0 0 1', '-1: 0 0 1', '2: 0 0 nan'):
        with pytest.raises(ConfigurationError, match='time_s: fx fy fz'):
            parse_target_schedule([entry])


def test_it_seeks_at_the_approach_speed_even_where_the_gain_alone_would_creep():
    """A small set-point on a stiff law: w_f f_t / k = 25 x 2 / 8000 = 6 mm/s, yet it seeks at 2 cm/s."""
    loop = make_loop(target=(0.0, 0.0, 2.0))
    loop.stiffness = np.array([8000.0] * 3)
    shifts, _ = run(loop, surface=1.0, steps=100, k=8000.0)
    np.testing.assert_allclose(np.diff(shifts), 0.02 * PERIOD, rtol=1e-9)
