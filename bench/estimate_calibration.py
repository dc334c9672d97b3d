"""The sensorless estimate on four MuJoCo plants, before and after its calibration (~/calibrate's core).

For each plant (model-matched; joint damping; joint friction; armature, damping and friction together, all unknown
to the controller's URDF model) panda_wall_force_cancel runs on MuJoCo, and the estimator (WrenchEstimator, the
controller's model) is fed the run's states, as the controller computes it: once as it is, once with the joint
residual a calibration identified on that plant. The calibration is its own short run in free space: the
controller, at the circle's start (8 cm from the wall), adds its calibration motion to a fixed reference and fits
the joint residual (fc_impedance/core/estimate_calibration.py). Printed per plant: the estimate's error in steady
contact (relative to the wall force: median / max; contact samples above 20 % of the peak, 50 ms from onset and
release left out) and |estimate| in free space (median / max, every sample without contact).

    .venv/bin/python bench/estimate_calibration.py [--duration 5] [--calibration-s 4]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fc_impedance.core.wrench_estimate import WrenchEstimator  # noqa: E402
from fc_sim.core.runner import run_scenario  # noqa: E402
from fc_sim.core.scenario import load_scenario  # noqa: E402

PLANTS = (('matched', (0.0, 0.0, 0.0)), ('joint damping 1 N m s/rad', (0.0, 1.0, 0.0)),
          ('joint friction 0.5 N m', (0.0, 0.0, 0.5)), ('armature 0.1, damping 1, friction 0.5', (0.1, 1.0, 0.5)))
EDGE_S = 0.05


def scenario_on(effects, duration):
    scenario = load_scenario(ROOT / 'config' / 'panda_wall_force_cancel.yaml')
    scenario.simulator['duration_s'] = duration
    scenario.simulator['engine'] = 'mujoco'
    for name, value in zip(('joint_armature', 'joint_damping', 'joint_friction'), effects, strict=True):
        scenario.simulator[name] = [value]
    return scenario


def calibrate(effects, seconds):
    """The joint residual a calibration identifies on this plant (a free-space run at the circle's start)."""
    scenario = scenario_on(effects, seconds + 0.1)
    scenario.trajectory.update({'kind': 'fixed_point', 'center': [0.5, 0.0, 0.4]})
    scenario.controller.update({'calibration.at_start': True, 'calibration.duration_s': seconds})
    controller = scenario.make_controller()
    run_scenario(scenario, controller=controller)
    if controller.calibration_result is None:
        raise SystemExit(f'the calibration failed: {controller.calibration_message}')
    return controller.calibration_result


def estimates(scenario, series, residual):
    law, reference = scenario.law(), scenario.pose_reference()
    estimator = WrenchEstimator(scenario.controller_model(), law.task, law.impedance, scenario.control_period,
                                scenario.controller['wrench_estimate.cutoff_hz'], mode='force_cancel')
    estimator.residual = residual
    return np.array([estimator.update(t, series.q[k], series.dq[k], reference.sample_pose(t))
                     for k, t in enumerate(series.t)])


def figures(series, estimate):
    force = series.wrench[:, 0]
    touching = series.t[force > 0.0]
    steady = ((force > 0.2 * force.max()) & (series.t > touching[0] + EDGE_S) & (series.t < touching[-1] - EDGE_S))
    relative = np.abs(estimate[steady, 0] - force[steady]) / force[steady]
    free = np.linalg.norm(estimate[force == 0.0, :3], axis=1)
    return np.median(relative), relative.max(), np.median(free), free.max()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--duration', type=float, default=5.0, help='length of the wall run (s)')
    parser.add_argument('--calibration-s', type=float, default=4.0, help='length of the calibration motion (s)')
    args = parser.parse_args()
    print(f'panda_wall_force_cancel on MuJoCo, {args.duration:g} s; calibration: {args.calibration_s:g} s of motion '
          'in free space per plant')
    print(f"{'plant':<40}{'':<8}{'steady contact: median':>24}{'max':>9}{'free space |F^|: median':>26}{'max':>9}"
          f"{'wall s':>8}")
    for label, effects in PLANTS:
        start = time.perf_counter()
        scenario = scenario_on(effects, args.duration)
        series = run_scenario(scenario)
        residual = calibrate(effects, args.calibration_s)
        for when, fitted in (('before', None), ('after', residual)):
            median, largest, free_median, free_max = figures(series, estimates(scenario, series, fitted))
            seconds = f'{time.perf_counter() - start:8.1f}' if when == 'after' else ''
            print(f"{label if when == 'before' else '':<40}{when:<8}{median:>24.2%}{largest:>9.2%}"
                  f'{free_median:>24.2f} N{free_max:>7.2f} N{seconds}')

if __name__ == '__main__':
    main()
