"""How each law degrades when the plant has what the controller's URDF model does not know.

The Panda scenarios run offline on MuJoCo twice: model-matched (no armature, damping or friction) and with
joint armature, viscous damping and dry friction in MuJoCo only. Prints, per law: peak contact force, the target
impedance's prediction (hogan, force-cancel), free-space RMS tracking error and the error at the deepest contact.

    .venv/bin/python bench/model_mismatch.py [--armature 0.1] [--damping 1.0] [--friction 0.5] [--duration 5]
"""

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fc_impedance.analysis.metrics import compute_metrics  # noqa: E402
from fc_impedance.tools.reproduce import predicted_peak  # noqa: E402
from fc_sim.core.runner import run_scenario  # noqa: E402
from fc_sim.core.scenario import load_scenario  # noqa: E402

MODES = ('hogan', 'force_cancel', 'adaptive')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--armature', type=float, default=0.1, help='rotor inertia per joint (kg m^2)')
    parser.add_argument('--damping', type=float, default=1.0, help='viscous joint damping (N m s/rad)')
    parser.add_argument('--friction', type=float, default=0.5, help='dry joint friction (N m)')
    parser.add_argument('--duration', type=float, default=5.0, help='scenario length (s)')
    args = parser.parse_args()
    print(f'Panda on MuJoCo, {args.duration:g} s; mismatch: armature {args.armature:g} kg m^2, damping '
          f'{args.damping:g} N m s/rad, friction {args.friction:g} N m per joint (unknown to the controller)')
    print(f"{'law':<14}{'plant':<11}{'peak N':>9}{'predicted N':>13}{'diff':>9}{'free RMS mm':>13}"
          f"{'max contact dev mm':>20}{'wall s':>8}")
    for mode in MODES:
        for label, effects in (('matched', (0.0, 0.0, 0.0)), ('mismatch', (args.armature, args.damping,
                                                                           args.friction))):
            scenario = load_scenario(ROOT / 'config' / f'panda_wall_{mode}.yaml')
            scenario.simulator['duration_s'] = args.duration
            for name, value in zip(('joint_armature', 'joint_damping', 'joint_friction'), effects, strict=True):
                scenario.simulator[name] = [value]
            start = time.perf_counter()
            metrics = compute_metrics(run_scenario(scenario, engine='mujoco'))
            seconds = time.perf_counter() - start
            predicted = predicted_peak(scenario)
            difference = f'{metrics["peak_contact_force_n"] / predicted - 1:+.2%}' if predicted else '—'
            print(f"{mode:<14}{label:<11}{metrics['peak_contact_force_n']:9.2f}"
                  f"{predicted if predicted else float('nan'):13.2f}{difference:>9}"
                  f"{metrics['free_space_rms_error_m'] * 1e3:13.3f}{metrics['max_contact_deviation_m'] * 1e3:20.2f}"
                  f'{seconds:8.1f}')


if __name__ == '__main__':
    main()
