"""The Panda press scenarios offline (builtin plant, the controller's model matched): force control meets its bands
on the table and the 10-degree slope, with the sensor (hogan) and without (force_cancel). The bands are the
targets' (bench/force_control.py prints the same numbers); they are metrics, no timing is involved."""

from pathlib import Path

import numpy as np
import pytest

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.core.errors import ForceControlError
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

CONFIG = Path(__file__).resolve().parents[1] / 'config'


@pytest.mark.parametrize('name', ['panda_press_hogan', 'panda_press_force_cancel', 'panda_press_slope_hogan',
                                  'panda_press_slope_force_cancel'])
def test_the_panda_presses_the_set_point_while_it_slides(name):
    metrics = compute_metrics(run_scenario(load_scenario(CONFIG / f'{name}.yaml')))
    sensor = name.endswith('_hogan')
    print(f"{name}: mean {metrics['mean_force_error_n']:+.4f} N, RMS {metrics['rms_force_error_n']:.4f} N, "
          f"overshoot {metrics['first_contact_overshoot_n']:.2f} N, settled {metrics['settling_time_s']:.3f} s, "
          f"tangential {metrics['tangential_rms_error_m'] * 1e3:.3f} mm")
    assert metrics['force_setpoint_n'] == pytest.approx(10.0) and metrics['sliding_samples'] > 6000
    assert abs(metrics['mean_force_error_n']) <= (0.1 if sensor else 0.2)
    assert metrics['rms_force_error_n'] <= (0.3 if sensor else 0.5)
    assert metrics['first_contact_overshoot_n'] <= 5.0
    assert metrics['contact_losses'] == 0 and metrics['settling_time_s'] <= 0.5
    assert 1.5 < metrics['first_contact_s'] < 1.65  # 3 cm at 2 cm/s, and the impedance's lag
    if not sensor:
        assert metrics['estimate_rms_error_n'] < 0.05


def test_a_target_in_the_other_frame_is_turned_into_the_tool_axes():
    scenario = load_scenario(CONFIG / 'panda_press_force_cancel.yaml')
    controller = scenario.make_controller()
    with pytest.raises(ForceControlError, match='needs the tool orientation the reference holds'):
        controller.set_target_wrench('panda_link0', (0.0, 0.0, -12.0))  # no reference yet
    q, dq = scenario.initial_state()
    controller.update(0, tuple(q), tuple(dq), controller.make_reference('', *scenario.pose_reference()
                                                                       .sample_message(0.0)))
    controller.set_target_wrench('panda_link0', (0.0, 0.0, -12.0))  # down, in the base frame: the tool's +z
    np.testing.assert_allclose(controller.force_loop.target, (0.0, 0.0, 12.0), atol=1e-12)
    with pytest.raises(ForceControlError, match='along x'):
        controller.set_target_wrench('panda_link0', (3.0, 0.0, -12.0))  # sideways: not a force axis
    np.testing.assert_allclose(controller.force_loop.target, (0.0, 0.0, 12.0), atol=1e-12)
