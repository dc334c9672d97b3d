"""The force-control metrics (fc_impedance/analysis/press_metrics.py) on a run written by hand, whose every number
follows from its construction."""

import numpy as np
import pytest

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.analysis.press_metrics import press_metrics
from fc_impedance.core.timeseries import TimeSeries

RATE = 1000


def hand_run(dropout=False):
    """The tool presses down (normal -z) on a table: no force until 1 s, then 14 N at once falling to the 10 N
    set-point by 1.2 s; it slides along x from 2 s to 4 s (x_d moves), with 0.3 N of square-wave force error and
    2 mm of sideways error; the set-point steps to 15 N at 3 s and the force follows 50 ms later; the estimate
    reads 0.2 N high throughout, and 0.05 N in free space."""
    t = np.arange(0, 5 * RATE) / RATE
    setpoint = np.where(t < 3.0, 10.0, 15.0)
    force = np.zeros_like(t)
    touching = t >= 1.0
    force[touching] = 10.0 + 4.0 * np.clip((1.2 - t[touching]) / 0.2, 0.0, 1.0)
    sliding = (t >= 2.0) & (t < 4.0)
    force[sliding] += 0.3 * np.where(np.arange(len(t))[sliding] % 2 == 0, 1.0, -1.0)
    force[t >= 3.0] = np.where(t[t >= 3.0] < 3.05, 10.0, force[t >= 3.0] + 5.0)
    if dropout:
        force[4500:4503] = 0.0
    x_d = np.zeros((len(t), 3))
    x_d[:, 2] = 0.4
    x_d[:, 0] = 0.5 + 0.05 * np.clip(t - 2.0, 0.0, 2.0)
    x = x_d.copy()
    x[:, 2] -= 0.03
    x[sliding, 1] += 0.002
    wrench = np.zeros((len(t), 3))
    wrench[:, 2] = -force
    estimate = wrench.copy()
    estimate[:, 2] -= np.where(touching, 0.2, 0.05)
    target = np.zeros((len(t), 3))
    target[:, 2] = -setpoint
    zeros = np.zeros((len(t), 7))
    return TimeSeries('hand', 'force_cancel', t, zeros, zeros, x, x_d, wrench, zeros, wall_normal=(0.0, 0.0, -1.0),
                      force_target=target, force_estimate=estimate)


def test_each_metric_is_the_one_the_run_was_built_with():
    metrics = press_metrics(hand_run())
    assert metrics['force_setpoint_n'] == 10.0 and metrics['first_contact_s'] == 1.0
    assert metrics['first_contact_overshoot_n'] == pytest.approx(4.0)
    # within 5 % (0.5 N) once 10 + 4 (1.2 - t) / 0.2 <= 10.5: t >= 1.175 s
    assert metrics['settling_time_s'] == pytest.approx(0.175, abs=1.01e-3)  # 1.175 s itself: at the band's edge
    assert metrics['force_setpoint_changes'] == [[3.0, 15.0]]
    assert metrics['setpoint_step_settling_s'] == [pytest.approx(0.05)]
    # sliding 2-4 s, less the 50 ms of re-settling, the last sample of the stroke (x_d still from there on)
    assert metrics['sliding_samples'] == 2000 - 50
    assert metrics['mean_force_error_n'] == pytest.approx(0.0, abs=2e-3)
    assert metrics['rms_force_error_n'] == pytest.approx(0.3)
    assert metrics['rms_force_error_pct'] == pytest.approx(100 * 0.3 / np.mean([10.0] * 1000 + [15.0] * 950),
                                                           rel=1e-3)
    assert metrics['estimate_rms_error_n'] == pytest.approx(0.2)
    assert metrics['free_space_estimate_median_n'] == pytest.approx(0.05)
    assert metrics['tangential_rms_error_m'] == pytest.approx(0.002)
    assert metrics['contact_losses'] == 0


def test_a_force_that_falls_to_zero_is_a_contact_loss():
    assert press_metrics(hand_run(dropout=True))['contact_losses'] == 1


def test_a_force_that_never_settles_has_no_settling_time_and_no_contact_has_no_numbers():
    run = hand_run()
    run.wrench[1000:2000, 2] = -12.0  # 2 N above the set-point until the slide starts
    assert np.isnan(press_metrics(run)['settling_time_s'])
    run.wrench[:, 2] = 0.0
    metrics = press_metrics(run)
    assert np.isnan(metrics['first_contact_s']) and metrics['contact_losses'] == 0


def test_compute_metrics_adds_them_and_keeps_the_tracking_settling_apart():
    metrics = compute_metrics(hand_run())
    assert metrics['settling_time_s'] == pytest.approx(0.175, abs=1.01e-3) and 'tracking_settling_time_s' in metrics
