"""One sweep case, from its payload to its row: the same code runs it in a Ray worker and in the serial loop.

A case that the sampled-stability check refuses, that the loader refuses (a singular pose, an impossible
combination), or whose run diverges gives a row that says so; nothing a case does stops the sweep.
"""

import json
import math
import os
import re
import socket
import tempfile
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

from fc_impedance.core.errors import DivergenceError, FcImpedanceError, UnstableSamplingError
from fc_impedance.tools.sweep_spec import code_version

#: A row's status: ok (run to its end), diverged (DivergenceError), unstable (refused by the sampled-stability check,
#: not run), refused (the scenario loader or the stability check refused the configuration), error (a bug).
#: simulated_stable: ran to its end with a smooth command (torque_roughness below ROUGH_LIMIT).
STATUSES = ('ok', 'diverged', 'unstable', 'refused', 'error')
#: Fixed columns of every row (name, kind); kinds: int, float, str, bool.
META_COLUMNS = [('case_index', 'int'), ('case_hash', 'str'), ('scenario', 'str'), ('status', 'str'),
                ('message', 'str'), ('mode', 'str'), ('engine', 'str'), ('control_rate_hz', 'float'),
                ('duration_s', 'float'), ('seed', 'int'), ('draw', 'int'), ('overrides', 'str')]
METRIC_COLUMNS = [('sampled_stable', 'bool'), ('spectral_radius', 'float'), ('decay_rate_per_s', 'float'),
                  ('stability_worst_case', 'str'), ('peak_contact_force_n', 'float'),
                  ('predicted_peak_contact_force_n', 'float'), ('peak_relative_to_prediction', 'float'),
                  ('peak_tangential_force_n', 'float'), ('free_space_rms_error_m', 'float'),
                  ('settling_time_s', 'float'), ('tracking_error_at_0p1s_m', 'float'),
                  ('max_contact_deviation_m', 'float'), ('contact_duration_s', 'float'),
                  ('first_contact_s', 'float'), ('max_abs_torque_nm', 'float'), ('max_abs_weight', 'float'),
                  ('divergence_time_s', 'float'), ('torque_roughness', 'float'), ('simulated_stable', 'bool')]
PERIOD_KEYS = ('peak_contact_force_n', 'free_space_rms_error_m', 'max_tracking_error_m', 'max_abs_weight')
TAIL_COLUMNS = [('code_version', 'str'), ('runtime_s', 'float'), ('worker', 'str')]
#: Columns that differ between two runs of the same case (the rest must be equal value for value).
RUN_COLUMNS = ('runtime_s', 'worker')
#: Simulator parameters the target impedance's prediction does not use (the plant's own physics): a prediction is
#: reused across cases that differ only in these.
PLANT_ONLY = ('engine', 'joint_armature', 'joint_damping', 'joint_friction', 'physics_substeps', 'max_joint_speed')
#: torque_roughness above this: the run chattered (a geometric middle of the gap torque_roughness shows).
ROUGH_LIMIT = 0.1
_DIVERGED_AT = re.compile(r'diverged at t = ([-+0-9.eE]+) s')
_PREDICTIONS = {}


def parameter_kind(spec, name, values) -> str:
    """Column kind of a varied parameter: its type when every value is a scalar, else json (a list per row)."""
    if name == 'scenario':
        return 'str'
    if any(isinstance(value, (list, tuple, dict)) for value in values):
        return 'json'
    kinds = {bool: 'bool', int: 'int', float: 'float', str: 'str'}
    found = {kinds.get(type(value), 'json') for value in values}
    if found == {'int', 'float'}:
        return 'float'
    return found.pop() if len(found) == 1 else 'json'


def row_columns(spec) -> list:
    """Every column of the SPEC's rows, in order: meta, varied parameters, metrics, per period, run facts."""
    by_case = {}
    for case in spec.cases:
        for name, value in case.values.items():
            by_case.setdefault(name, []).append(value)
    parameters = [(name, parameter_kind(spec, name, by_case.get(name, []))) for name in spec.varied_names
                  if name != 'scenario']
    periods = [(f'period_{k}.{key}', 'float') for k in range(1, (spec.periods or 0) + 1) for key in PERIOD_KEYS]
    return META_COLUMNS + parameters + METRIC_COLUMNS + periods + TAIL_COLUMNS


def absolute_descriptions(sections, base_folder: Path) -> list:
    """Sections with relative robot_description_file paths made absolute: the case file lives in a temp folder."""
    fixed = []
    for key, flat in sections:
        flat = dict(flat)
        name = flat.get('robot_description_file')
        if isinstance(name, str) and name.strip() and not name.startswith('package://') and \
                not Path(name).is_absolute() and (base_folder / name).is_file():
            flat['robot_description_file'] = str((base_folder / name).resolve())
        fixed.append([key, flat])
    return fixed


def load_case(payload):
    """The case's Scenario (load_scenario of its own parameter file), stability not checked yet."""
    from fc_impedance.tools.sweep_spec import case_document
    from fc_sim.core.scenario import load_scenario
    base_folder = Path(payload['base_folder'])
    document = case_document(absolute_descriptions(payload['sections'], base_folder))
    # Under the sweep's scratch folder when this machine has it (the driver removes it, so a worker killed while it
    # loads a case leaves nothing behind); else the system's temp folder.
    scratch = payload.get('scratch')
    with tempfile.TemporaryDirectory(prefix='fc-sweep-case-', dir=scratch if scratch and os.path.isdir(scratch)
                                     else None) as folder:
        path = Path(folder) / f"{payload['scenario']}.yaml"
        path.write_text(yaml.safe_dump(document, sort_keys=False))
        try:
            scenario = load_scenario(path, check_stability=False)
        except FcImpedanceError as error:  # the message names the temp file: name the case's base instead
            raise type(error)(str(error).replace(str(path), f"{payload['scenario']} (case {payload['index']})")) \
                from None
    scenario.path = base_folder / f"{payload['scenario']}.yaml"
    return scenario


def sampled_verdict(scenario):
    """(SampledStability, stable?) for the scenario's law at its rate; the numbers even when the margin is missed."""
    required = scenario.controller['stability.min_decay_rate']
    # -inf: the check returns its figures instead of raising; the verdict applies the scenario's own margin.
    probe = replace(scenario, controller={**scenario.controller, 'stability.min_decay_rate': -math.inf})
    result = probe.check_sampled_stability()
    return result, result.is_stable(required)


def predicted_peak_for(scenario):
    """The target impedance's predicted peak (hogan, force_cancel; else None), computed once per worker for cases
    that differ only in the plant's own physics."""
    from fc_impedance.tools.reproduce import predicted_peak
    if scenario.controller['mode'] not in ('hogan', 'force_cancel'):
        return None
    simulator = {name: value for name, value in scenario.simulator.items() if name not in PLANT_ONLY}
    key = json.dumps([scenario.name, scenario.controller, scenario.trajectory, simulator], sort_keys=True,
                     default=repr)
    if key not in _PREDICTIONS:
        _PREDICTIONS[key] = predicted_peak(scenario)
    return _PREDICTIONS[key]


def torque_roughness(series) -> float:
    """mean |second difference of the command| / mean |command| after the start-up transient (dimensionless).

    A sampled loop that the check calls unstable need not diverge: against a wall that only pushes, the growing
    contact mode is capped by losing contact, and the arm chatters on the wall with a command that alternates from
    one period to the next. Over sweeps/stability_map.yaml's 512 cases: every run the check calls stable at most
    2.7e-3 (stiff walls and impacts included), every chattering run at least 2.2."""
    from fc_impedance.analysis.metrics import FREE_SPACE_AFTER_S
    torque = series.torque[series.t > FREE_SPACE_AFTER_S]
    if len(torque) < 3:
        return math.nan
    level = float(np.mean(np.abs(torque)))
    return float(np.mean(np.abs(np.diff(torque, 2, axis=0)))) / level if level > 0.0 else 0.0


def empty_row(payload, columns) -> dict:
    row = {name: None for name, _ in columns}
    row.update({'case_index': payload['index'], 'case_hash': payload['case_hash'], 'scenario': payload['scenario'],
                'seed': payload['seed'], 'draw': payload['draw'],
                'overrides': json.dumps(payload['overrides'], sort_keys=True), 'code_version': code_version(),
                'worker': f'{socket.gethostname()}:{os.getpid()}'})
    row.update({name: value for name, value in payload['values'].items() if name in row})
    return row


def run_case(payload, columns) -> dict:
    """The row of one case (never raises for what a case does; ``status`` says what happened)."""
    from fc_impedance.analysis.metrics import compute_metrics, period_metrics
    from fc_sim.core.runner import run_scenario
    start = time.perf_counter()
    row = empty_row(payload, columns)
    try:
        if payload['code_version'] != code_version():
            raise RuntimeError(f"this worker runs code {code_version()}, the sweep {payload['code_version']}: every "
                               'machine of the cluster needs the same checkout')
        scenario = load_case(payload)
        row.update(mode=scenario.controller['mode'], engine=scenario.simulator['engine'],
                   control_rate_hz=scenario.simulator['control_rate_hz'], duration_s=scenario.simulator['duration_s'])
        stability, stable = sampled_verdict(scenario)
        row.update(sampled_stable=stable, spectral_radius=stability.spectral_radius,
                   decay_rate_per_s=stability.decay_rate, stability_worst_case=stability.worst_case)
        if not stable and not payload['run_unstable']:
            row.update(status='unstable', message=(
                f'not run: the sampled-stability check refuses it (spectral radius {stability.spectral_radius:.4f}, '
                f"{stability.worst_case}, decay rate {stability.decay_rate:.3g}/s < "
                f"{scenario.controller['stability.min_decay_rate']:g}/s)"))
            return row
        if payload['predict']:
            row['predicted_peak_contact_force_n'] = predicted_peak_for(scenario)
        try:
            series = run_scenario(scenario)
        except DivergenceError as error:
            found = _DIVERGED_AT.search(str(error))
            row.update(status='diverged', message=str(error).splitlines()[0], simulated_stable=False,
                       divergence_time_s=float(found.group(1)) if found else math.nan)
            return row
        metrics = compute_metrics(series)
        row['torque_roughness'] = torque_roughness(series)
        row['simulated_stable'] = row['torque_roughness'] < ROUGH_LIMIT
        row.update({name: metrics.get(name) for name, _ in METRIC_COLUMNS if name in metrics})
        row['max_abs_torque_nm'] = max(metrics['max_abs_torque_nm'])
        predicted = row['predicted_peak_contact_force_n']
        if predicted and metrics['peak_contact_force_n'] > 0.0:  # out of contact there is nothing to compare
            row['peak_relative_to_prediction'] = metrics['peak_contact_force_n'] / predicted - 1.0
        if payload['periods']:
            for entry in period_metrics(series, scenario.trajectory['period_s']):
                row.update({f"period_{entry['period']}.{key}": entry.get(key) for key in PERIOD_KEYS})
        row.update(status='ok', message='')
    except UnstableSamplingError as error:  # raised by a check other than the one above (a delay bound, ...)
        row.update(status='unstable', message=str(error).splitlines()[0])
    except FcImpedanceError as error:
        row.update(status='refused', message=str(error).splitlines()[0])
    except Exception as error:  # noqa: BLE001 (a bug in one case must not lose the others: the row carries it)
        where = traceback.extract_tb(error.__traceback__)[-1]
        row.update(status='error', message=f'{type(error).__name__}: {error} ({Path(where.filename).name}:'
                                            f'{where.lineno})'.replace('\n', ' '))
    finally:
        row['runtime_s'] = time.perf_counter() - start
    return row
