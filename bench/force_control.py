"""Force control's targets: the Panda pressing on a table (and a 10-degree slope) it does not know, offline.

Runs the press scenarios (config/panda_press_*.yaml) and prints their force metrics
(fc_impedance/analysis/press_metrics.py) against the targets:
- builtin plant, model matched: sensorless (force_cancel) |mean force error| <= 0.2 N (2 %) and RMS <= 0.5 N while
  sliding; with the sensor (hogan) <= 0.1 N and <= 0.3 N; first-contact overshoot <= 5 N at the 2 cm/s approach;
  no contact loss; settled within 0.5 s of contact; the slope within the same bands along its normal; the set-point
  step 5 -> 15 N (its overshoot is reported, the bands are the press's);
- MuJoCo, wall friction 0.3 and the joint mismatch of bench/model_mismatch.py (armature 0.1 kg m^2, damping
  1 N m s/rad, friction 0.5 N m per joint, unknown to the controller), after calibration: sensorless |mean| <= 5 %,
  RMS <= 10 %; sensor |mean| and RMS <= 2 %; the calibrated estimate in free space <= 0.5 N median. The sensorless
  rows run before and after a calibration: a free-space run at the scenario's start (calibration.at_start) writes
  calibration.file, which the press then loads (as a user calibrates once and keeps the file).

    .venv/bin/python bench/force_control.py [--only builtin|mujoco] [--armature 0.1] [--damping 1] [--friction 0.5]
"""

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fc_impedance.analysis.metrics import compute_metrics  # noqa: E402
from fc_sim.core.runner import run_scenario  # noqa: E402
from fc_sim.core.scenario import load_scenario  # noqa: E402

BUILTIN = ('panda_press_hogan', 'panda_press_force_cancel', 'panda_press_slope_hogan',
           'panda_press_slope_force_cancel', 'panda_press_step_hogan', 'panda_press_step_force_cancel')
MUJOCO = ('panda_press_hogan', 'panda_press_force_cancel', 'panda_press_slope_hogan', 'panda_press_slope_force_cancel')


def load(name, mismatch=None):
    scenario = load_scenario(ROOT / 'config' / f'{name}.yaml')
    if mismatch is not None:
        scenario.simulator.update({'engine': 'mujoco', 'wall.friction': 0.3, 'joint_armature': [mismatch[0]],
                                   'joint_damping': [mismatch[1]], 'joint_friction': [mismatch[2]]})
    return scenario


def calibration_file(name, mismatch, folder) -> str:
    """A calibration on the plant at the scenario's start (free space, 3 cm above the surface), kept in a file."""
    scenario = load(name, mismatch)
    path = str(Path(folder) / f'{name}.calibration.yaml')
    scenario.controller.update({'force_control.autostart': False, 'calibration.at_start': True,
                                'calibration.file': path})
    scenario.simulator['duration_s'] = scenario.controller['calibration.duration_s'] + 0.1
    controller = scenario.make_controller()
    run_scenario(scenario, controller=controller)
    if controller.calibration_result is None:
        raise SystemExit(f'{name}: the calibration failed: {controller.calibration_message}')
    return path


def judge(metrics, bands) -> str:
    failed = [label for label, ok in bands(metrics) if not ok]
    return 'met' if not failed else 'NOT met: ' + ', '.join(failed)


def builtin_bands(metrics, sensor: bool, step: bool):
    mean, rms = abs(metrics['mean_force_error_n']), metrics['rms_force_error_n']
    mean_band, rms_band = (0.1, 0.3) if sensor else (0.2, 0.5)
    bands = [(f'mean <= {mean_band:g} N', mean <= mean_band), (f'RMS <= {rms_band:g} N', rms <= rms_band),
             ('mean <= 2 %', abs(metrics['mean_force_error_pct']) <= 2.0), ('no contact loss',
                                                                            metrics['contact_losses'] == 0),
             ('settled <= 0.5 s', metrics['settling_time_s'] <= 0.5)]
    if not step:  # the overshoot target is the 10 N press's
        bands.append(('overshoot <= 5 N', metrics['first_contact_overshoot_n'] <= 5.0))
    return bands


def mujoco_bands(metrics, sensor: bool, calibrated: bool):
    mean, rms = abs(metrics['mean_force_error_pct']), metrics['rms_force_error_pct']
    if sensor:
        return [('mean <= 2 %', mean <= 2.0), ('RMS <= 2 %', rms <= 2.0)]
    bands = [('mean <= 5 %', mean <= 5.0), ('RMS <= 10 %', rms <= 10.0)]
    if calibrated:
        bands.append(('free-space estimate <= 0.5 N median', metrics['free_space_estimate_median_n'] <= 0.5))
    return bands


def row(label, plant, metrics, seconds, verdict):
    estimate = metrics.get('estimate_rms_error_n', float('nan'))
    free = metrics.get('free_space_estimate_median_n', float('nan'))
    print(f"{label:<46}{plant:<18}{metrics['force_setpoint_n']:>5.0f}{metrics['mean_force_error_n']:>+9.3f}"
          f"{metrics['mean_force_error_pct']:>+8.2f}{metrics['rms_force_error_n']:>8.3f}"
          f"{metrics['rms_force_error_pct']:>7.2f}{metrics['first_contact_overshoot_n']:>8.2f}"
          f"{metrics['settling_time_s']:>7.3f}{metrics['contact_losses']:>5d}{estimate:>8.3f}{free:>8.3f}"
          f"{metrics['tangential_rms_error_m'] * 1e3:>8.3f}{seconds:>6.1f}  {verdict}")


def header():
    print(f"{'scenario':<46}{'plant':<18}{'set N':>5}{'mean N':>9}{'mean %':>8}{'RMS N':>8}{'RMS %':>7}"
          f"{'over N':>8}{'settle':>7}{'loss':>5}{'est N':>8}{'free N':>8}{'tan mm':>8}{'wall':>6}  targets")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--only', choices=('builtin', 'mujoco'), default=None)
    parser.add_argument('--armature', type=float, default=0.1, help='rotor inertia per joint (kg m^2)')
    parser.add_argument('--damping', type=float, default=1.0, help='viscous joint damping (N m s/rad)')
    parser.add_argument('--friction', type=float, default=0.5, help='dry joint friction (N m)')
    args = parser.parse_args()
    print('force errors while sliding, after settling (the re-settling after a set-point step left out); est N: the '
          "estimate's RMS error there; free N: |estimate| median before contact; tan mm: RMS error across the normal")
    header()
    if args.only != 'mujoco':
        for name in BUILTIN:
            start = time.perf_counter()
            metrics = compute_metrics(run_scenario(load(name)))
            row(name, 'builtin, matched', metrics, time.perf_counter() - start,
                judge(metrics, lambda m, n=name: builtin_bands(m, n.endswith('_hogan'), '_step_' in n)))
    if args.only != 'builtin':
        mismatch = (args.armature, args.damping, args.friction)
        plant = 'mujoco, mismatch'
        print(f'mujoco, mismatch: wall friction 0.3; per joint armature {args.armature:g} kg m^2, damping '
              f'{args.damping:g} N m s/rad, friction {args.friction:g} N m, unknown to the controller')
        with tempfile.TemporaryDirectory() as folder:
            for name in MUJOCO:
                sensor = name.endswith('_hogan')
                for calibrated in ((False,) if sensor else (False, True)):
                    start = time.perf_counter()
                    scenario = load(name, mismatch)
                    if calibrated:
                        scenario.controller['calibration.file'] = calibration_file(name, mismatch, folder)
                    metrics = compute_metrics(run_scenario(scenario))
                    label = name + ('' if sensor else (', calibrated' if calibrated else ', uncalibrated'))
                    verdict = judge(metrics, lambda m, s=sensor, c=calibrated: mujoco_bands(m, s, c))
                    if not sensor and not calibrated:
                        verdict = f'(before calibration; {verdict})'
                    row(label, plant, metrics, time.perf_counter() - start, verdict)


if __name__ == '__main__':
    main()
