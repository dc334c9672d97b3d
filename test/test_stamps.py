"""Stamps on the step grid (fc_impedance.core.stamps): integer ns per step, and back to the runner's very float."""

import subprocess
import sys

from fc_impedance.core.stamps import NS_PER_S, stamp_time, step_index, step_stamp_ns


def test_step_stamps_by_hand():
    assert NS_PER_S == 10 ** 9
    assert step_stamp_ns(3, 1000.0) == 3_000_000
    assert [step_stamp_ns(k, 3.0) for k in range(4)] == [0, 333_333_333, 666_666_667, 1_000_000_000]
    assert step_index(666_666_667, 3.0) == 2 and step_index(666_000_000, 3.0) == 2 and step_index(0, 3.0) == 0


def test_grid_stamps_turn_back_into_the_runners_float_bit_for_bit():
    for rate in (1000.0, 3.0, 7.0, 500.0, 333.0):
        differs = 0
        for k in range(20000):
            t = stamp_time(step_stamp_ns(k, rate), rate)
            assert t == k * (1.0 / rate) and step_index(step_stamp_ns(k, rate), rate) == k
            differs += step_stamp_ns(k, rate) / 1e9 != k * (1.0 / rate)
        if rate in (1000.0, 7.0):
            assert differs  # the trap: ns / 1e9 is not always the runner's k * (1 / rate)


def test_stamps_off_the_grid_are_plain_seconds():
    assert stamp_time(1_500_001, 1000.0) == 1_500_001 / 1e9
    assert stamp_time(-2_000_000, 1000.0) == -2 * (1.0 / 1000.0)


def test_the_module_loads_no_ros():
    code = 'import sys, fc_impedance.core.stamps; print(any(m.startswith(("rclpy", "rosidl")) for m in sys.modules))'
    assert subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, check=True).stdout == 'False\n'
