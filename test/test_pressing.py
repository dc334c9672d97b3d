"""Force control in the controller core (fc_impedance/core/pressing.py), without ROS: the paper's arm pressing on its
wall (closed-form plant, fast), the requests and their refusals, the bump-free switches, a lost sensor.

The scene: the paper's arm at rest at (0.80, 0.75) m, a fixed reference there, the wall x = 0.83 m 3 cm away, which
the controller does not know; force control along base x with a 20 N set-point.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from fc_impedance.core.errors import ConfigurationError, ForceControlError
from fc_impedance.core.stamps import step_stamp_ns
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'
RATE = 1000.0


def scene(case='hogan', autostart=True, duration=2.5, **controller):
    scenario = load_scenario(CONFIG / f'case1_{case}.yaml')
    scenario.simulator.update({'duration_s': duration, 'wall.point': [0.83, 0.0, 0.0]})
    scenario.trajectory.update({'kind': 'fixed_point', 'center': [0.8, 0.75]})
    scenario.controller.update({'force_control.autostart': autostart, 'force_control.target': [20.0, 0.0, 0.0],
                                'force_control.selection': [True, False, False], **controller})
    return scenario


class Loop:
    """The runner's loop by hand, so that a test can act between steps."""

    def __init__(self, scenario, log=None):
        self.scenario = scenario
        self.logs = []
        self.controller = scenario.make_controller(log=log or (lambda level, text: self.logs.append((level, text))))
        self.plant = scenario.plant()
        self.trajectory = scenario.pose_reference()
        self.k = 0

    def step(self, wrench=None):
        controller, k = self.controller, self.k
        q, dq, force = self.plant.sample()
        reference = controller.make_reference('', *self.trajectory.sample_message(k / RATE))
        measured = (force if wrench is None else wrench) if controller.wants_wrench else None
        command = controller.update(step_stamp_ns(k, RATE), q, dq, reference, measured)
        self.plant.step(command.efforts, 1.0 / RATE)
        self.k += 1
        return command, force

    def run(self, steps):
        return [self.step() for _ in range(steps)]


@pytest.mark.parametrize('mode', ['hogan', 'force_cancel'])
def test_the_arm_seeks_the_wall_at_the_approach_speed_and_presses_the_set_point(mode):
    series = run_scenario(scene(mode))
    force = series.wrench[:, 0]
    first = int(np.argmax(force > 0.0))
    velocity = np.gradient(series.x[:, 0], series.t)
    # before contact the tool follows the equilibrium advancing at 2 cm/s (after the impedance's lag B/K = 33 ms)
    np.testing.assert_allclose(velocity[200:first - 20], 0.02, rtol=2e-3)
    assert 1.45 < series.t[first] < 1.55
    assert np.all(force[first:] > 0.0)                               # no contact loss once touched
    assert force[-100:] == pytest.approx(20.0, rel=1e-3)               # the set-point, measured by the plant
    np.testing.assert_array_equal(series.force_target[:, 0], 20.0)
    if mode == 'force_cancel':  # the loop closed on the estimate, which matches the wall force in steady contact
        assert series.force_estimate[-100:, 0] == pytest.approx(force[-100:], rel=2e-3)
    else:
        assert np.all(np.isnan(series.force_estimate))  # Hogan has no estimate of its own


def test_force_control_off_takes_the_plain_step_and_starts_bump_free():
    plain, pressed = Loop(scene(autostart=False)), Loop(scene(autostart=False))
    for _ in range(300):
        first, _ = plain.step()
        second, _ = pressed.step()
        assert first.efforts == second.efforts
    assert not pressed.controller._shaping  # off: the step tests one attribute and takes the usual path
    message = pressed.controller.start_force_control()
    assert 'force control on (from /reference): x 20 N along the base frame' in message
    first, _ = plain.step()
    second, _ = pressed.step()
    assert first.efforts == second.efforts  # the first shaped step is /reference itself: no bump
    assert pressed.controller.status_values()['force_control'] == 'seeking'


def test_stop_returns_the_equilibrium_to_the_reference_and_the_force_goes_away_smoothly():
    loop = Loop(scene(duration=5.0))
    loop.run(1700)
    pressed = loop.controller.force_loop.shift[0]
    assert pressed == pytest.approx(0.03 + 20.0 / 3000.0, abs=1e-3)  # the gap and 20 N over K (Hogan)
    assert 'returns to /reference' in loop.controller.stop_force_control()
    shifts, forces = [], []
    while loop.controller.force_loop.engaged:
        _, force = loop.step()
        shifts.append(loop.controller.force_loop.shift[0])
        forces.append(force[0])
    assert np.all(np.diff(shifts) <= 0.0) and np.all(np.diff(shifts) >= -0.02 / RATE - 1e-15)
    assert len(shifts) == pytest.approx(pressed / 0.02 * RATE, abs=2)
    assert max(np.abs(np.diff(forces))) < 0.1  # 20 N to 0 over a third of a second, no step
    assert loop.controller.status_values()['force_control'] == 'off'
    assert ('info', f'force control off at t = {(loop.k - 1) / RATE:.3f} s (back at /reference)') in loop.logs


def test_a_stamped_target_applies_from_its_step():
    loop = Loop(scene(duration=3.0))
    loop.run(1800)
    controller = loop.controller
    controller.on_target_wrench(step_stamp_ns(1805, RATE), '', (30.0, 0.0, 0.0), 0.0)
    for k in range(1800, 1805):
        loop.step()
        assert controller.force_loop.target[0] == 20.0, k
    loop.step()
    assert controller.force_loop.target[0] == 30.0
    loop.run(1000)
    assert loop.plant.contact_force()[0] == pytest.approx(30.0, rel=1e-3)


@pytest.mark.parametrize('frame, values, reason', [
    ('world', (20.0, 0.0, 0.0), "frame 'world'"),
    ('', (math.nan, 0.0, 0.0), 'finite'),
    ('', (math.inf, 0.0, 0.0), 'finite'),
    ('', (20.0, 0.0, 0.0, 0.0, 0.0, 1.0), 'moment'),
    ('', (20.0, 0.0, 5.0), "task 'planar_xy' does not have"),
    ('', (20.0, 5.0, 0.0), 'does not select'),
    ('', (60.0, 0.0, 0.0), 'exceeds'),
    ('tool0', (20.0, 0.0, 0.0), 'needs the tool orientation')])
def test_a_bad_target_is_refused_in_one_line_and_nothing_changes(frame, values, reason):
    loop = Loop(scene())
    loop.run(10)
    controller = loop.controller
    before = controller.status_values()
    with pytest.raises(ForceControlError, match=reason) as refused:
        controller.set_target_wrench(frame, values)
    assert '\n' not in str(refused.value)
    controller.on_target_wrench(step_stamp_ns(20, RATE), frame, values, 0.0)  # the topic: counted, refused
    after = controller.status_values()
    assert after['rejected_inputs'] == before['rejected_inputs'] + 1
    assert after['force_target_n'] == before['force_target_n'] == [20.0, 0.0, 0.0]
    assert not controller._targets


def test_start_is_refused_without_a_sound_force_and_in_adaptive_mode():
    adaptive = Loop(scene('force_cancel', autostart=False, mode='adaptive'))
    adaptive.run(5)
    with pytest.raises(ForceControlError, match='adaptive law'):
        adaptive.controller.start_force_control()
    assert adaptive.controller.status_values()['force_control'] == 'off'
    with pytest.raises(ConfigurationError, match='autostart with mode adaptive'):
        scene('force_cancel', mode='adaptive').make_controller()
    hogan = Loop(scene(autostart=False))
    hogan.run(5)
    hogan.step(wrench=(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0))  # the sensor fails: hogan falls back to force_cancel
    with pytest.raises(ForceControlError, match="hogan's force sensor is lost"):
        hogan.controller.start_force_control()


def test_losing_the_sensor_while_pressing_holds_the_force_and_reports_it():
    """Hogan's fallback is force-cancel, whose contact stiffness is another: the equilibrium moves once so that the
    new law presses what Hogan's did, then holds (no force to close on)."""
    loop = Loop(scene(duration=3.0))
    loop.run(1800)
    controller = loop.controller
    hogan_stiffness = controller.force_loop.stiffness[0]
    loop.step(wrench=(math.nan,) * 6)
    assert controller.wrench_fallback
    held = controller.force_loop.shift.copy()
    fallback_stiffness = controller.force_loop.stiffness[0]
    assert hogan_stiffness == 3000.0 and fallback_stiffness > 1.1 * hogan_stiffness  # m_a = 0.167 kg > M = 0.15
    forces = [loop.step()[1][0] for _ in range(500)]
    np.testing.assert_array_equal(controller.force_loop.shift, held)
    assert min(forces) > 19.0 and max(forces) < 21.0  # held as it was: 20 N x k_fc / k_hogan = 22.3 N
    level, message, values = controller.health(0.0)
    assert values['force_control'] == 'no_force'
    assert level == 'warn' and 'hogan without its force sensor' in message  # today's fallback rule first
    assert any(level == 'warn' and 'no force to close on' in text for level, text in loop.logs)
    assert any('force_cancel takes over from hogan while pressing' in text for _, text in loop.logs)


def test_a_mode_switch_while_pressing_keeps_the_force():
    loop = Loop(scene(duration=4.0))
    loop.run(1800)
    controller = loop.controller
    controller.reconfigure({**controller.params, 'mode': 'force_cancel'})
    forces = [loop.step()[1][0] for _ in range(1500)]
    assert min(forces) > 19.0 and max(forces) < 21.0 and forces[-1] == pytest.approx(20.0, rel=1e-3)


def test_a_running_loop_refuses_a_change_of_its_axes_but_takes_new_limits():
    loop = Loop(scene(duration=3.0))
    loop.run(1700)
    controller = loop.controller
    with pytest.raises(ConfigurationError, match='stop it before changing'):
        controller.reconfigure({**controller.params, 'force_control.selection': [False, True, False],
                                'force_control.target': [0.0, 20.0, 0.0]})
    assert controller.params['force_control.selection'] == [True, False, False]
    controller.reconfigure({**controller.params, 'force_control.target': [25.0, 0.0, 0.0]})
    loop.run(1000)
    assert loop.plant.contact_force()[0] == pytest.approx(25.0, rel=1e-3)


def test_a_reset_starts_the_episode_over():
    loop = Loop(scene(duration=3.0))
    loop.run(1700)
    loop.controller.reset()
    assert loop.controller.force_loop.shift.tolist() == [0.0, 0.0, 0.0]
    assert loop.controller.status_values()['force_control'] == 'seeking'  # autostart again


def test_without_a_surface_the_tool_stops_at_the_deviation_limit_holds_and_says_so():
    loop = Loop(scene(duration=5.0, **{'force_control.max_deviation_m': 0.04}))
    loop.scenario.simulator['wall.point'] = [1.5, 0.0, 0.0]
    loop.plant = loop.scenario.plant()  # the wall out of reach: nothing to press on
    loop.run(3500)
    controller = loop.controller
    assert controller.force_loop.shift[0] == 0.04
    position = loop.plant.contact_point()[0]
    assert position == pytest.approx(0.8 + 0.04, abs=1e-4)  # where it stopped, the reference plus the limit
    loop.run(500)
    assert loop.plant.contact_point()[0] == pytest.approx(position, abs=1e-6)  # and it stays
    level, message, values = controller.health(0.0)
    assert values['force_control'] == 'at_limit' and level == 'warn' and 'deviation limit' in message
    limit_reports = [text for _, text in loop.logs if 'deviation limit' in text]
    assert len(limit_reports) == 1 and 'no surface within 0.04 m of /reference' in limit_reports[0]


def test_without_an_estimate_the_equilibrium_holds_and_a_start_is_refused():
    loop = Loop(scene('force_cancel', duration=3.0))
    loop.run(1800)
    controller = loop.controller
    held = controller.force_loop.shift.copy()
    real = controller._estimate
    controller._estimate = lambda *arguments: None  # the model gives none (a singular Λ)
    loop.run(100)
    np.testing.assert_array_equal(controller.force_loop.shift, held)
    assert controller.status_values()['force_control'] == 'no_force'
    controller._estimate = real
    loop.run(10)
    assert controller.status_values()['force_control'] == 'pressing'
    singular = Loop(scene('force_cancel', autostart=False))
    reference = singular.controller.make_reference('', (1.5, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.0,) * 3, (0.0,) * 3)
    singular.controller.update(0, (0.0, 0.0), (0.0, 0.0), reference)  # stretched out: J D^-1 J^T is singular
    with pytest.raises(ForceControlError, match='the model gives no estimate'):
        singular.controller.start_force_control()
    assert singular.controller.status_values()['force_control'] == 'off'
