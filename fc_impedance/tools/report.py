"""fc-report: metrics, figures and the report from recorded bags, beside the offline runner's values.

    fc-report BAG_DIR... [--out DIR] [--offline DIR] [--tolerance REL]

Each bag is read with the bag reader (rosbags' AnyReader: not the recorder's code path) into a TimeSeries. The
scenario a bag ran is the parameter file the bring-up saved beside it (``BAG_DIR/scenario.yaml``), else
``config/<bag name>.yaml``: it gives the arm model and the wall for the figures. ``--offline`` names a folder
written by fc-reproduce (its metrics.json); the report then shows the paper, the offline runner and the ROS graph
side by side, and the largest relative difference between the last two (exit 1 if it exceeds ``--tolerance``).
``--mujoco`` names an fc-reproduce --engine mujoco folder: a "MuJoCo" column, and the reference of the bags recorded
on MuJoCo (fc-bringup --engine mujoco; the engine is in the saved parameter file). Any arm: n joints by name, the
tool position from the URDF model, the target impedance's predicted peak in the arm table.
"""

import argparse
import json
import math
import sys
from pathlib import Path

from fc_impedance.analysis.metrics import compute_metrics, free_space_torque_agreement
from fc_impedance.tools.cli import UsageError, default_config_dir, exits_cleanly

#: A bag directory holds the parameter file it was recorded with under this name (written by fc-bringup).
SCENARIO_FILE_IN_BAG = 'scenario.yaml'
#: Metrics compared between the offline runner and the ROS graph and its bags (within 1e-6 relative).
COMPARED_METRICS = ('peak_contact_force_n', 'contact_duration_s', 'tracking_error_at_0p1s_m',
                    'free_space_rms_error_m', 'max_abs_torque_nm')


def scenario_for_bag(bag: Path):
    """The Scenario a bag was recorded with (its saved parameter file, else config/<name>.yaml), or None."""
    from fc_sim.core.scenario import load_scenario
    for candidate in (bag / SCENARIO_FILE_IN_BAG, default_config_dir() / f'{bag.name}.yaml'):
        if candidate.is_file():
            return load_scenario(candidate, check_stability=False)
    return None


def series_from_bag(bag: Path, scenario=None):
    """TimeSeries of one bag, named after its directory, with the scenario's arm and wall when known.

    The simulator publishes the state at t = duration too (and the controller answers it); a run logs the samples
    t_0 … t_(N-1), so the series is cut to the scenario's N steps."""
    from fc_impedance.bags.reader import timeseries_from_bag
    scenario = scenario_for_bag(bag) if scenario is None else scenario
    if scenario is None:
        return timeseries_from_bag(bag, name=bag.name)
    import numpy as np
    wall = scenario.plane_wall()
    series = timeseries_from_bag(  # the tool position from the plant's model, as the offline runner logs it
        bag, name=bag.name, mode=scenario.controller['mode'], joint_names=scenario.simulator['joint_names'],
        model=scenario.plant_model(), task_dims=2 if scenario.controller['task'] == 'planar_xy' else 3,
        wall_normal=tuple(wall.normal),
        wall_position_x=wall.point[0] if np.allclose(wall.normal, (1.0, 0.0, 0.0)) else math.nan)
    return series.head(scenario.steps)


def peak_weight_from_status(bag: Path):
    """Largest |w| the controller reported in its recorded status (5 Hz wall samples of a running peak), or None."""
    from fc_impedance.bags.reader import STATUS, open_bag, read_bag
    with open_bag(bag) as reader:
        if not any(connection.topic == STATUS for connection in reader.connections):
            return None
    peaks = [float(pair.value) for msg in read_bag(bag, [STATUS])[STATUS].messages for pair in msg.values
             if pair.key == 'peak_abs_weight']
    return max(peaks) if peaks else None


def relative_differences(first: dict, second: dict) -> dict:
    """{scenario: largest relative difference over COMPARED_METRICS} for the scenarios both hold."""
    differences = {}
    for name in sorted(set(first) & set(second)):
        if name.startswith('_'):
            continue
        worst = 0.0
        for key in COMPARED_METRICS:
            a, b = first[name].get(key), second[name].get(key)
            for x, y in zip(a if isinstance(a, list) else [a], b if isinstance(b, list) else [b], strict=True):
                if x is None or y is None or (isinstance(x, float) and math.isnan(x) and math.isnan(y)):
                    continue
                worst = max(worst, abs(x - y) / max(abs(x), abs(y), 1e-12))
        differences[name] = worst
    return differences


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='fc-report', description=__doc__.splitlines()[0])
    parser.add_argument('bags', nargs='+', type=Path, metavar='BAG_DIR', help='bag directories (rosbag2, MCAP)')
    parser.add_argument('--out', type=Path, default=Path('runs/report'), help='output directory (created)')
    parser.add_argument('--offline', type=Path, default=None,
                        help='fc-reproduce output folder to compare against (its metrics.json)')
    parser.add_argument('--mujoco', type=Path, default=None, metavar='DIR',
                        help='fc-reproduce --engine mujoco output: its metrics become a "MuJoCo" column')
    parser.add_argument('--tolerance', type=float, default=1e-6,
                        help='largest accepted relative difference offline vs graph (default 1e-6)')
    parser.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    return parser.parse_args(argv)


@exits_cleanly
def main(argv=None) -> int:
    args = parse_args(argv)
    for bag in args.bags:
        if not (bag / 'metadata.yaml').is_file():
            raise UsageError(f'{bag} is not a bag directory (no metadata.yaml); record one with fc-bringup --record')
    runs = {}
    scenarios = {bag.name: scenario_for_bag(bag) for bag in args.bags}  # read once per bag
    for bag in args.bags:
        series = series_from_bag(bag, scenarios[bag.name])
        if series.name in runs:
            raise UsageError(f'two bags are named {series.name}; bag directories must have distinct names')
        runs[series.name] = series
        print(f'  read  {bag}: {len(series.t)} steps, mode {series.mode}')
    graph = {name: compute_metrics(series) for name, series in runs.items()}
    # The plant engine each bag was recorded on (its saved parameter file; builtin when unknown).
    engines = {name: scenario.simulator['engine'] if scenario is not None else 'builtin'
               for name, scenario in scenarios.items()}
    for bag in args.bags:  # the arm table's columns: the engine, and the target impedance's own prediction
        graph[bag.name]['engine'] = engines[bag.name]
        scenario = scenarios[bag.name]
        if scenario is not None and scenario.uses_urdf:
            from fc_impedance.tools.reproduce import predicted_peak
            if (predicted := predicted_peak(scenario)) is not None:
                graph[bag.name]['predicted_peak_contact_force_n'] = predicted
    for bag in args.bags:
        if runs[bag.name].mode == 'adaptive' and (peak := peak_weight_from_status(bag)) is not None:
            graph[bag.name]['max_abs_weight'] = peak  # weights are not on the loop topics: the controller's status
    graph_extra = {}
    if 'case1_hogan' in runs and 'case1_force_cancel' in runs:
        graph_extra = {'free_space_torque_agreement': free_space_torque_agreement(runs['case1_hogan'],
                                                                                  runs['case1_force_cancel'])}
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    columns, extra, differences = None, {**graph_extra, 'arm_title': 'ROS graph (bags)'}, {}
    if args.offline is not None:
        metrics_file = args.offline / 'metrics.json'
        if not metrics_file.is_file():
            raise UsageError(f'{metrics_file} does not exist; run fc-reproduce --out {args.offline} first')
        offline = json.loads(metrics_file.read_text())
        offline_extra = offline.pop('_comparisons', {})
        # Each bag beside the offline run on its own engine: builtin bags here, MuJoCo bags against --mujoco.
        offline = {name: offline[name] for name in graph if name in offline and engines[name] == 'builtin'}
        columns = {'offline runner': offline, 'ROS graph (bags)': graph}
        agreement = {'offline runner': offline_extra.get('free_space_torque_agreement'),
                     'ROS graph (bags)': graph_extra.get('free_space_torque_agreement')}
        extra = {'free_space_torque_agreement': {k: v for k, v in agreement.items() if v is not None},
                 'arm_title': 'ROS graph (bags)'}
        differences = relative_differences(offline, graph)
        extra['arm_sources'] = {'offline runner': _others(json.loads(metrics_file.read_text()))}
    if args.mujoco is not None:
        mujoco_file = args.mujoco / 'metrics.json'
        if not mujoco_file.is_file():
            raise UsageError(f'{mujoco_file} does not exist; run fc-reproduce --engine mujoco --out {args.mujoco} '
                             'first')
        mujoco_all = json.loads(mujoco_file.read_text())
        mujoco_extra = mujoco_all.pop('_comparisons', {})
        differences.update(relative_differences(
            {name: mujoco_all[name] for name in graph if name in mujoco_all and engines[name] == 'mujoco'},
            {name: values for name, values in graph.items() if engines[name] == 'mujoco'}))
        columns = dict(columns or {'ROS graph (bags)': graph})
        columns['MuJoCo (offline)'] = {name: mujoco_all[name] for name in graph if name in mujoco_all}
        if isinstance(extra.get('free_space_torque_agreement'), dict) and \
                mujoco_extra.get('free_space_torque_agreement') is not None:
            extra['free_space_torque_agreement']['MuJoCo (offline)'] = mujoco_extra['free_space_torque_agreement']
        extra.setdefault('arm_sources', {})['MuJoCo (offline)'] = _others(mujoco_all)
    document = {**graph, '_comparisons': {**graph_extra, 'offline_vs_graph_relative_difference': differences}}
    (out / 'metrics.json').write_text(json.dumps(document, indent=2, sort_keys=True) + '\n')

    figures = []
    if not args.no_figures:
        from fc_impedance.analysis.figures import write_figures
        figures = write_figures(runs, out / 'figures')
    from fc_impedance.analysis.report import format_claims_table, write_report
    if differences:
        worst = max(differences.values())
        extra['description'] = (
            f'Every metric below was computed from the recorded bags ({", ".join(str(b) for b in args.bags)}), read '
            f'with rosbags\' AnyReader. Offline runner vs ROS graph: largest relative difference {worst:.2e} over '
            f'{", ".join(COMPARED_METRICS)} (accepted: {args.tolerance:g}).')
    report = write_report(graph, out / 'report.md', figures, extra=extra, columns=columns)
    print()
    print(format_claims_table(graph, extra=extra, columns=columns))
    print()
    for name, difference in differences.items():
        verdict = 'ok' if difference <= args.tolerance else 'TOO LARGE'
        print(f'offline vs ROS graph ({engines[name]}), {name}: largest relative difference {difference:.2e} '
              f'({verdict})')
    print(f'report: {report}')
    return 1 if any(d > args.tolerance for d in differences.values()) else 0


def _others(metrics: dict) -> dict:
    """The scenarios of arms other than the paper's in a metrics.json (for the report's arm table)."""
    return {name: values for name, values in metrics.items()
            if not name.startswith('_') and isinstance(values, dict) and values.get('joint_count', 2) != 2}


if __name__ == '__main__':
    sys.exit(main())
