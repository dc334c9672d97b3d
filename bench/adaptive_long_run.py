"""The adaptive law left running: the remedies tried, on the paper's arm and the Panda, builtin and MuJoCo.

Runs config/case2_adaptive_long.yaml (60 periods) and config/panda_wall_adaptive_long.yaml (20 periods) under each
variant of the update law, on the builtin plant and on MuJoCo with the mismatch of bench/model_mismatch.py (joint
armature 0.1 kg m^2, damping 1 N m s/rad, friction 0.5 N m the controller does not know), and prints one table of
per-period figures (first / extreme / last values, from fc_impedance.analysis.metrics.period_metrics) and the
targets of docs/adaptive.md with pass/fail. Variants the project does not ship (the oracle, e-modification) are
defined here, as experiments.

    .venv/bin/python bench/adaptive_long_run.py [--plants paper,panda,...] [--variants remedy,oracle,...]
                                                [--periods N] [--jobs 2] [--json results.json]

Slow: the full table is about 45 runs of 200-600 s of simulated time (an hour or more on two cores).
"""

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fc_impedance.analysis.metrics import period_metrics  # noqa: E402
from fc_impedance.analysis.periods import arm_targets, paper_arm_targets, release_force, summarize  # noqa: E402
from fc_impedance.core.errors import DivergenceError  # noqa: E402
from fc_impedance.core.laws import AdaptiveLaw  # noqa: E402
from fc_impedance.core.task_laws import TaskAdaptiveLaw  # noqa: E402
from fc_sim.core.runner import run_scenario  # noqa: E402
from fc_sim.core.scenario import load_scenario  # noqa: E402

MISMATCH = {'joint_armature': [0.1], 'joint_damping': [1.0], 'joint_friction': [0.5]}
#: plant name: (scenario file, engine, simulator overrides, last-period free-space RMS target in m or None)
PLANTS = {
    'paper': ('case2_adaptive_long', 'builtin', {}, None),
    'paper_mujoco': ('case2_adaptive_long', 'mujoco', MISMATCH, None),
    'panda': ('panda_wall_adaptive_long', 'builtin', {}, 0.005),
    'panda_mujoco': ('panda_wall_adaptive_long', 'mujoco', MISMATCH, 0.008),
}
PAPER_LAW = {'adaptive.contact_force_n': 0.0, 'adaptive.leak_rate': 0.0}
ORACLE_GATE = {'adaptive.contact_force_n': 0.5, 'adaptive.contact_hold_s': 0.0, 'adaptive.contact_lookback_s': 0.0,
               'adaptive.leak_rate': 0.0}

#: The dead zone reads |K e + B e'| from the library's gate, which it never lets close (threshold 1 MN).
DEAD_ZONE_GATE = {'adaptive.contact_force_n': 1e6, 'adaptive.contact_hold_s': 0.0, 'adaptive.contact_lookback_s': 0.0,
                  'adaptive.leak_rate': 0.0}
DEAD_ZONE_N = 3.0


def bound_for(name):
    """Weight bound of the sigma and projection variants: above what the remedy needs (|w| <= 50.6 on the paper's
    arm, <= 4.4 on the Panda), so that they act only on drift."""
    return 55.0 if name.startswith('paper') else 5.0


#: variant: (description, controller overrides (a function of the plant name), law class or None, plants or None)
VARIANTS = {
    'paper': ("the paper's law (19)", lambda plant: PAPER_LAW, None, None),
    'sigma': ('switching sigma-modification, sigma 1/s', lambda plant: {
        **PAPER_LAW, 'adaptive.robustness': 'sigma', 'adaptive.weight_bound': bound_for(plant)}, None, None),
    'projection': ('projection onto |w_i| <= bound', lambda plant: {
        **PAPER_LAW, 'adaptive.robustness': 'projection', 'adaptive.weight_bound': bound_for(plant)}, None, None),
    'e_mod': ('e-modification towards w(0), nu 10', lambda plant: PAPER_LAW, 'EModification', None),
    'leak': ('leak towards w(0) 0.1/s, no gate', lambda plant: {**PAPER_LAW, 'adaptive.leak_rate': 0.1}, None, None),
    'gate': ('gate only (no hold, look-back, leak)', lambda plant: {
        'adaptive.contact_hold_s': 0.0, 'adaptive.contact_lookback_s': 0.0, 'adaptive.leak_rate': 0.0}, None, None),
    'gate_hold': ('gate + hold', lambda plant: {'adaptive.contact_lookback_s': 0.0, 'adaptive.leak_rate': 0.0},
                  None, None),
    'gate_hold_lookback': ('gate + hold + look-back (no leak)', lambda plant: {'adaptive.leak_rate': 0.0}, None, None),
    'remedy': ("the shipped law: the scenario's gate + hold + look-back + leak", lambda plant: {}, None, None),
    'remedy_no_feedforward': ('the shipped law without the gravity feedforward (h(0): the arm\'s weight)',
                              lambda plant: {'adaptive.feedforward': 'none', 'adaptive.initial_weights_z': [52.5],
                                             'adaptive.initial_weights_ry': [2.4]}, None, ('panda', 'panda_mujoco')),
    'dead_zone': ("dead zone: no update while |K e + B e'| < 3 N", lambda plant: DEAD_ZONE_GATE, 'DeadZone', None),
    'oracle': ('frozen while the wall force is > 0 (needs a sensor)', lambda plant: ORACLE_GATE, 'Oracle', None),
    'frozen': ('no adaptation (gamma 1e9): h^ = h(0)', lambda plant: {'adaptive.gamma': 1e9}, None, None),
}
#: MuJoCo runs of the paper's arm are slow (about 1 ms of wall time per step): these variants only by default.
SLOW_PLANT_VARIANTS = ('paper', 'remedy', 'oracle', 'frozen')


class OracleAdaptiveLaw(AdaptiveLaw):
    """The library's gate, told by the measured wall force (what a sensorless law cannot know): the bound.
    ``wall_force`` is set from the plant's own sample before each step (``run_variant``)."""

    wall_force = 0.0

    def torque_scalars(self, t, q1, q2, dq1, dq2, ref, fx, fy):
        torque = super().torque_scalars(t, q1, q2, dq1, dq2, ref, fx, fy)
        self._pending = (*self._pending[:4], 1.0 if self.wall_force > 0.0 else 0.0)
        return torque


class OracleTaskAdaptiveLaw(TaskAdaptiveLaw):
    wall_force = 0.0

    def torque(self, t, q, dq, reference, wrench=None):
        torque = super().torque(t, q, dq, reference, wrench)
        self._pending = (*self._pending[:3], 1.0 if self.wall_force > 0.0 else 0.0)
        return torque


NU = 10.0


class EModificationAdaptiveLaw(AdaptiveLaw):
    """Narendra & Annaswamy's e-modification per column, towards w(0): w_i' = (19) - nu |s_i| (w_i - w_i(0))."""

    def advance(self, dt):
        if self._pending is None:
            return
        z, sx, sy = self._pending[:3]
        keep_x, keep_y = 1.0 - dt * NU * abs(sx), 1.0 - dt * NU * abs(sy)
        gx, gy = -dt * sx / self.gamma, -dt * sy / self.gamma
        self._wx = [keep_x * w + (1 - keep_x) * w0 + gx * zj
                    for w, w0, zj in zip(self._wx, self._initial_x, z, strict=True)]
        self._wy = [keep_y * w + (1 - keep_y) * w0 + gy * zj
                    for w, w0, zj in zip(self._wy, self._initial_y, z, strict=True)]
        self._pending = None


class EModificationTaskAdaptiveLaw(TaskAdaptiveLaw):
    def advance(self, dt):
        if self._pending is None:
            return
        z, gradient = self._pending[:2]
        keep = 1.0 - dt * NU * np.abs(gradient)
        self._weights = (self._weights * keep + self.initial_weights * (1.0 - keep)
                         + np.outer(z, -dt * gradient / self.gamma))
        self._pending = None


class DeadZoneAdaptiveLaw(AdaptiveLaw):
    """The classic dead zone (Ioannou & Sun § 8.5.4): no update while the error is at the level of the
    approximation error; here while |K e + B e'| < DEAD_ZONE_N."""

    def _gate_allows(self, dt):
        return self._pending[4] >= DEAD_ZONE_N


class DeadZoneTaskAdaptiveLaw(TaskAdaptiveLaw):
    def _gate_allows(self, dt):
        return self._pending[3] >= DEAD_ZONE_N


LAW_CLASSES = {'DeadZone': (DeadZoneAdaptiveLaw, DeadZoneTaskAdaptiveLaw),
               'Oracle': (OracleAdaptiveLaw, OracleTaskAdaptiveLaw),
               'EModification': (EModificationAdaptiveLaw, EModificationTaskAdaptiveLaw)}


def run_variant(scenario, engine, law_class):
    """Run ``scenario`` through the controller core with its adaptive law turned into the bench's own class (same
    parameters, same state); the oracle is told the wall force the plant computed for the step."""
    controller = scenario.make_controller()
    plant = scenario.plant(engine)
    if law_class is not None:
        law = controller.laws['adaptive']
        closed_form, task_space = LAW_CLASSES[law_class]
        law.__class__ = closed_form if isinstance(law, AdaptiveLaw) else task_space
        if law_class == 'Oracle':
            sample = plant.sample

            def sample_and_tell():
                q, dq, wrench = sample()
                law.wall_force = float(np.linalg.norm(np.asarray(wrench, dtype=float)[:3]))
                return q, dq, wrench
            plant.sample = sample_and_tell
    return run_scenario(scenario, plant=plant, controller=controller)


def hogan_peak(scenario) -> float:
    """Hogan's peak for the scenario's impedance: the paper's 141.63 N, the Panda's 19.68 N (predicted)."""
    if scenario.uses_urdf:
        from fc_impedance.analysis.contact_prediction import predict_peak_contact_force
        return predict_peak_contact_force(scenario, 'hogan')
    from fc_impedance.analysis.inertia_tuning import predict_for_scenario
    return predict_for_scenario(scenario).hogan_n


def run_one(job):
    """Worker: one (plant, variant) run; returns a JSON-ready dict (per-period metrics, targets, wall time)."""
    plant, variant, periods = job
    file, engine, simulator, rms_limit = PLANTS[plant]
    _, overrides, law_class, _ = VARIANTS[variant]
    scenario = load_scenario(ROOT / 'config' / f'{file}.yaml')
    scenario.simulator.update(simulator)
    scenario.controller.update(overrides(plant))
    if periods:
        scenario.simulator['duration_s'] = periods * scenario.reference_period
    result = {'plant': plant, 'variant': variant, 'engine': engine, 'status': 'ok'}
    start = time.perf_counter()
    try:
        series = run_variant(scenario, engine, law_class)
    except DivergenceError as error:
        result['status'] = f"diverged at t = {str(error).split('t = ')[1].split(' s')[0]} s"
        result['wall_s'] = time.perf_counter() - start
        return result
    result['wall_s'] = time.perf_counter() - start
    per_period = period_metrics(series, scenario.reference_period)
    hogan = hogan_peak(scenario)
    result.update(periods=per_period, summary=summarize(per_period), release_force_n=release_force(series),
                  hogan_peak_n=hogan)
    targets = paper_arm_targets(per_period, hogan) if rms_limit is None else \
        arm_targets(per_period, hogan, rms_limit, result['release_force_n'])
    result['targets'] = [{'name': t.name, 'value': t.value, 'limit': t.limit, 'passed': t.passed} for t in targets]
    return result


def jobs_for(plants, variants, periods, every_variant_everywhere):
    jobs = []
    for plant in plants:
        for variant in variants:
            only = VARIANTS[variant][3]
            if only is not None and plant not in only:
                continue
            if plant == 'paper_mujoco' and variant not in SLOW_PLANT_VARIANTS and not every_variant_everywhere:
                continue
            jobs.append((plant, variant, periods))
    return jobs


def print_table(results):
    header = (f"{'plant':<13}{'variant':<23}{'status':<24}{'peak first/min/max N':>23}{'change':>9}"
              f"{'free RMS first/last/max>1 mm':>30}{'|w| first10/last10':>20}{'release N':>10}{'targets':>9}"
              f"{'wall s':>8}")
    print(header)
    print('-' * len(header))
    for r in results:
        if r['status'] != 'ok':
            print(f"{r['plant']:<13}{r['variant']:<23}{r['status']:<24}{'':>109}{r['wall_s']:8.0f}")
            continue
        s = r['summary']
        weights = f"{s['weight_first_ten']:.2f}/{s['weight_last_ten']:.2f}" if 'weight_first_ten' in s else '—'
        passed = f"{sum(t['passed'] for t in r['targets'])}/{len(r['targets'])}"
        status = f"ok, {s['periods']} periods"
        print(f"{r['plant']:<13}{r['variant']:<23}{status:<24}"
              f"{s['peak_first_n']:>9.2f}/{s['peak_min_n']:.2f}/{s['peak_max_n']:.2f}"
              f"{s['peak_largest_change']:>9.2%}"
              f"{s['free_rms_first_m'] * 1e3:>14.3f}/{s['free_rms_last_m'] * 1e3:.3f}/"
              f"{s['free_rms_max_after_first_m'] * 1e3:.3f}"
              f"{weights:>20}{r['release_force_n']:>10.2f}{passed:>9}"
              f"{r['wall_s']:8.0f}")


def print_targets(results):
    for r in results:
        if r['variant'] != 'remedy':
            continue
        print(f"\ntargets, {r['plant']} ({r['engine']}), the shipped law:")
        if r['status'] != 'ok':
            print(f"  FAIL  no divergence: {r['status']}")
            continue
        print('  pass  no divergence')
        for t in r['targets']:
            print(f"  {'pass' if t['passed'] else 'FAIL'}  {t['name']}: {t['value']:.4g} ({t['limit']})")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--plants', default=','.join(PLANTS), help=f"comma-separated, of {', '.join(PLANTS)}")
    parser.add_argument('--variants', default=None, help=f"comma-separated, of {', '.join(VARIANTS)} (default: all; "
                        f"paper_mujoco only {', '.join(SLOW_PLANT_VARIANTS)})")
    parser.add_argument('--periods', type=int, default=0, help="periods to run (default: the scenario's 60 / 20)")
    parser.add_argument('--jobs', type=int, default=2, help='parallel runs')
    parser.add_argument('--json', type=Path, default=None, help='also write every per-period figure here')
    args = parser.parse_args()
    plants = args.plants.split(',')
    variants = args.variants.split(',') if args.variants else list(VARIANTS)
    unknown = [name for name in plants if name not in PLANTS] + [name for name in variants if name not in VARIANTS]
    if unknown:
        parser.error(f"unknown plant or variant: {', '.join(unknown)}")
    jobs = jobs_for(plants, variants, args.periods, every_variant_everywhere=args.variants is not None)
    print(f'{len(jobs)} runs, {args.jobs} at a time; mismatch on MuJoCo: armature 0.1 kg m^2, damping 1 N m s/rad, '
          'friction 0.5 N m per joint (unknown to the controller)')
    for name in variants:
        print(f'  {name:<23}{VARIANTS[name][0]}')
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.jobs), mp_context=get_context('fork')) as pool:
        results = list(pool.map(run_one, jobs))
    print()
    print_table(results)
    print_targets(results)
    print(f'\n{len(jobs)} runs in {time.perf_counter() - start:.0f} s')
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1) + '\n')


if __name__ == '__main__':
    main()
