"""fc-bringup: compose simulator, trajectory and impedance controller in one process, on one executor, and run a
scenario to completion.

    fc-bringup CONFIG.yaml [--duration S] [--timing lockstep|realtime] [--executor events|single] [--record BAG_DIR]

The YAML goes to the nodes the ROS way (``--ros-args --params-file CONFIG.yaml`` on the shared context), so each node
reads its own section; --duration and --timing override the simulator's parameters. The scenario is validated with
fc_sim.core.scenario.load_scenario first: bad input exits 2 with one line. A run that fails (lockstep timeout,
divergence) exits 1; a finished run prints a one-line summary and exits 0.

``run_graph`` does the same from Python and returns the TimeSeries of the run. ``Graph`` is the composition itself
(nodes, executor), for tests and benchmarks that act on the graph while it runs. Where the series comes from
(``collect``): True (what fc-bringup does) takes it from what the simulator and the trajectory node published, kept
by the nodes themselves as they publish (SimulatorNode.keep_series, TrajectoryNode.sample_log): no extra subscriber,
no message decoded twice, so the bring-up runs at the loop's own speed (a Python subscriber decoding every message
halved it: 2 308 against ~5 000 steps/s). 'topics' adds the Collector node, a subscriber of the loop topics, for
tests that check what went over the wire (and the controller's status); False keeps nothing.

Hook for more nodes (the recorder): ``Graph(extra_node_factories=[...])`` or ``EXTRA_NODE_FACTORIES``;
a factory is ``callable(context) -> rclpy.node.Node``, called after the core nodes exist and before anything spins,
on the same context (so the node reads its section of the parameter file). ``--record BAG_DIR`` adds
``recorder_factory(BAG_DIR)``. When the recording stops early (a write error: the disk is full), the run goes on to
its end (the recorder seals its bag and drops its subscriptions; simulator and controller do not notice), the summary
is printed, then one line on stderr gives the reason and fc-bringup exits EXIT_RECORDING_FAILED (3).
"""

import argparse
import gc
import importlib
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.context import Context
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.analysis.metrics import compute_metrics
from fc_impedance.core.errors import ConfigurationError, FcImpedanceError
from fc_impedance.core.stamps import step_stamp_ns
from fc_impedance.core.timeseries import TimeSeries
from fc_impedance.nodes import (
    CLOCK_TOPIC,
    COMMAND_TOPIC,
    DEFAULT_EXECUTOR,
    EXECUTORS,
    JOINT_STATES_TOPIC,
    LOOP_TOPICS,
    REFERENCE_TOPIC,
    SPIN_PERIOD_S,
    WRENCH_TOPIC,
    make_executor,
    spin_while,
)
from fc_impedance.nodes.controller_node import ImpedanceControllerNode
from fc_impedance.nodes.qos import COMMAND_QOS, JOINT_STATE_QOS, REFERENCE_QOS, STATUS_QOS, WRENCH_QOS
from fc_impedance.nodes.trajectory_node import TrajectoryNode
from fc_impedance.nodes.wire import JointStateCodec, ReferenceCodec, WrenchCodec
from fc_impedance.tools.cli import UsageError, exits_cleanly
from fc_sim.core.engine import ENGINES
from fc_sim.core.scenario import load_scenario
from fc_sim.nodes.simulator_node import SimulatorNode

TIMINGS = ('lockstep', 'realtime')
#: Extra node factories every Graph adds (see the module docstring).
EXTRA_NODE_FACTORIES = []
#: Wall seconds a Graph waits for discovery to match every endpoint before it starts anyway.
MATCH_TIMEOUT_S = 30.0
#: Exit code of a run whose recording stopped early (a write error: disk full); the recorder process exits the same.
EXIT_RECORDING_FAILED = 3
#: At the end of a recorded run, the recorder has written everything once nothing arrived for this long (wall s).
RECORDER_QUIET_S = 0.2


class GraphError(FcImpedanceError):
    """The graph did not run to the end (a node failed, or a deadline passed)."""


class RecorderUnavailableError(UsageError):
    """--record where the recorder cannot be imported (its bag libraries, rosbags and mcap, missing)."""


def recorder_factory(bag_dir, pace_lockstep: bool = True):
    """Factory of the recorder node writing to ``bag_dir``, imported only when asked for (it loads the bag
    libraries); RecorderUnavailableError with the reason when they are missing. ``pace_lockstep`` false: a recorder
    that does not pace the run (what pacing costs, bench/bench_ros.py)."""
    try:
        recorder_class = importlib.import_module('fc_impedance.nodes.recorder_node').Recorder
    except ImportError as error:
        raise RecorderUnavailableError(f'recording needs the recorder node (fc_impedance.nodes.recorder_node): '
                                       f'{error}') from None

    def make(context):
        # No start gate in one process: the graph spins nothing before every recorder subscription exists.
        return recorder_class(context=context, parameter_overrides=[
            Parameter('output', value=str(bag_dir)), Parameter('pace_lockstep', value=pace_lockstep),
            Parameter('start_gate_topics', value=[''])])  # [''] is 'none': rclpy types [] as bytes
    return make


class Collector(Node):
    """Stores what the loop topics carry, as floats keyed by stamp, for a TimeSeries of the run."""

    def __init__(self, joint_names, context=None):
        super().__init__('graph_collector', context=context)
        self._states_codec = JointStateCodec(joint_names)
        self._reference_reader = ReferenceCodec()
        self._joints = len(joint_names)
        self.states = {}       # ns -> (q..., dq..., effort...)
        self.references = {}   # ns -> x_d (3 floats)
        self.wrenches = {}     # ns -> (Fx, Fy, Fz)
        self.commands = []     # efforts in arrival order
        self.controller_status = {}
        self._latest_state = self._latest_wrench = -1
        self.rejected = 0      # messages that were not of the loop's shape
        self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, JOINT_STATE_QOS)
        self.create_subscription(MultiDOFJointTrajectory, REFERENCE_TOPIC, self._on_reference, REFERENCE_QOS)
        self.create_subscription(WrenchStamped, WRENCH_TOPIC, self._on_wrench, WRENCH_QOS)
        self.create_subscription(Float64MultiArray, COMMAND_TOPIC, self._on_command, COMMAND_QOS)
        self.create_subscription(DiagnosticStatus, '/impedance_controller/status', self._on_status, STATUS_QOS)

    def _on_state(self, msg):
        try:
            ns, q, dq = self._states_codec.read_message(msg)
        except FcImpedanceError:  # not a state of our joints
            self.rejected += 1
            return
        if ns < self._latest_state:  # the simulator was reset: a new episode
            self.states.clear()
            self.commands.clear()
        self._latest_state = ns
        try:
            effort = self._states_codec.read_effort_message(msg)
        except FcImpedanceError:
            effort = (0.0,) * self._joints
        self.states[ns] = (*q, *dq, *effort)

    def _on_reference(self, msg):
        try:
            ns, _, position, *_ = self._reference_reader.read_message(msg)
        except FcImpedanceError:
            self.rejected += 1
            return
        self.references[ns] = position  # a new episode overwrites, stamp by stamp

    def _on_wrench(self, msg):
        ns, _, values = WrenchCodec.read_message(msg)
        if ns < self._latest_wrench:
            self.wrenches.clear()
        self._latest_wrench = ns
        self.wrenches[ns] = values[:3]

    def _on_command(self, msg):
        if len(msg.data) != self._joints:
            self.rejected += 1
            return
        self.commands.append(tuple(msg.data))

    def _on_status(self, msg):
        self.controller_status = {value.key: value.value for value in msg.values}


class Graph:
    """Simulator, trajectory and controller (and a collector, and extra nodes) on one context and one executor.

    Use as a context manager; ``run()`` spins until the simulator is done. Every node, the executor and the context
    are destroyed by ``close()``.
    """

    def __init__(self, config_path, duration=None, timing=None, executor: str = DEFAULT_EXECUTOR,
                 collect: bool = True, extra_node_factories=(), simulator_overrides=(), log_level: str | None = None,
                 extra_ros_args=()):
        self.config_path = Path(config_path)
        self.scenario = load_scenario(self.config_path)  # ConfigurationError: one readable line
        overrides = [Parameter(name, value=value) for name, value in simulator_overrides]
        if duration is not None:
            overrides.append(Parameter('duration_s', Parameter.Type.DOUBLE, float(duration)))
        if timing is not None:
            if timing not in TIMINGS:
                raise UsageError(f"timing must be one of {', '.join(TIMINGS)}, got {timing!r}")
            overrides.append(Parameter('timing', Parameter.Type.STRING, timing))
        self.executor_kind = executor
        self.context = Context()
        ros_args = ['--ros-args', '--params-file', str(self.config_path)]
        if log_level is not None:
            ros_args += ['--log-level', log_level]
        ros_args += list(extra_ros_args)  # e.g. ['-r', 'impedance_controller:/joint_states:=/faulty'] (fault injection)
        rclpy.init(args=ros_args, context=self.context)
        self.nodes = []
        self._detached = []
        self.executor = None
        self.collector = None
        try:
            self.simulator = self._add(SimulatorNode(context=self.context, parameter_overrides=overrides))
            self.trajectory = self._add(TrajectoryNode(context=self.context))
            self.controller = self._add(ImpedanceControllerNode(context=self.context))
            if collect not in (True, False, 'topics'):
                raise UsageError(f"collect must be True, False or 'topics', got {collect!r}")
            self.collect = collect
            self.collector = (self._add(Collector(self.scenario.simulator['joint_names'], context=self.context))
                              if collect == 'topics' else None)
            if collect:
                self.simulator.keep_series()
                self.trajectory.sample_log = {}
            for factory in (*EXTRA_NODE_FACTORIES, *extra_node_factories):
                self._add(factory(self.context))
            self.executor = make_executor(executor, self.context)
            for node in self.nodes:
                self.executor.add_node(node)
        except ParameterException as error:  # e.g. a value of the wrong type in the file: rclpy refuses to declare
            self.close()
            raise ConfigurationError(f'{self.config_path}: {error}') from None
        except BaseException:
            self.close()
            raise

    def _add(self, node):
        self.nodes.append(node)
        return node

    def add_node(self, node) -> None:
        """Add a node (e.g. a test's client) to the graph's executor; it is destroyed with the graph."""
        self._add(node)
        self.executor.add_node(node)

    def remove_node(self, node) -> None:
        """Take a node off the executor (it stops answering); it is still destroyed with the graph."""
        self.executor.remove_node(node)
        self._detached.append(node)

    # ---- running --------------------------------------------------------------------------------------------------
    def matched(self) -> bool:
        """Every publisher of the loop topics matched with every subscriber the graph knows, and every
        subscription with a publisher (both directions: discovery can match one before the other)."""
        topics = (*LOOP_TOPICS, CLOCK_TOPIC)
        for node in self.nodes:
            for publisher in node.publishers:
                topic = publisher.topic_name
                if topic in topics and publisher.get_subscription_count() < node.count_subscribers(topic):
                    return False
            for subscription in node.subscriptions:
                topic = subscription.topic_name
                if topic in topics and subscription.get_publisher_count() < max(1, node.count_publishers(topic)):
                    return False
        return True

    def wait_matched(self, timeout_sec: float = MATCH_TIMEOUT_S) -> bool:
        """Wait (without spinning: discovery runs in the middleware's threads) until ``matched()``."""
        deadline = time.monotonic() + timeout_sec
        while not self.matched():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.005)
        return True

    def spin_until(self, condition, timeout_sec: float | None = None) -> bool:
        """Spin the executor until ``condition()``; False on timeout or shutdown."""
        return spin_while(self.executor, lambda: not condition(), self.context, timeout_sec)

    def recorders(self) -> list:
        """The recorder nodes of the graph (``--record``)."""
        return [node for node in self.nodes if callable(getattr(node, 'all_matched', None))]

    def run(self, timeout_sec: float | None = None) -> None:
        """Wait for matching (the recorders' too), then spin until the simulator is done, the collector has the last
        messages and the recorders have written what was still in flight.

        Raises GraphError when the simulator failed or ``timeout_sec`` passed first."""
        start = time.monotonic()
        self.wait_matched()
        recorders = self.recorders()
        if recorders and not self.spin_until(lambda: all(r.all_matched() for r in recorders), MATCH_TIMEOUT_S):
            raise GraphError('the recorder did not match the graph\'s publishers in time; nothing was run')
        if not self._spin_until_done(timeout_sec):
            raise GraphError(f'the graph did not finish within {timeout_sec} s (simulator at step '
                             f'{self.simulator.k}, {self.simulator.phase})')
        self.controller.run_finished()  # the states stop because the scenario ended, not because they are stale
        if self.simulator.failed:
            raise GraphError(f'simulator failed: {self.simulator.error}')
        if self.collector is not None:
            left = None if timeout_sec is None else max(1.0, timeout_sec - (time.monotonic() - start))
            self.spin_until(self._collected, left)
        if recorders:  # the last state and /clock may still be in flight to the recorder
            self.spin_until(lambda: all(r.quiet_for(RECORDER_QUIET_S) for r in recorders), 10.0)

    def _spin_until_done(self, timeout_sec) -> bool:
        """Spin until the simulator is done: spin_until_future_complete keeps the per-event loop in the
        executor (the EventsExecutor's is C++: about 20 % more steps/s than a spin_once loop in Python)."""
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        while not self.simulator.done:
            if not self.context.ok():
                return False
            chunk = SPIN_PERIOD_S * 10
            if deadline is not None:
                chunk = min(chunk, deadline - time.monotonic())
                if chunk <= 0.0:
                    return False
            self.executor.spin_until_future_complete(self.simulator.done_future, timeout_sec=chunk)
        return True

    def _collected(self) -> bool:
        steps = self.simulator.k
        rate = self.scenario.simulator['control_rate_hz']
        collector = self.collector
        last = step_stamp_ns(steps, rate)
        return (last in collector.states and step_stamp_ns(steps - 1, rate) in collector.references
                and step_stamp_ns(steps - 1, rate) in collector.wrenches and len(collector.commands) >= steps)

    @property
    def steps_per_second(self) -> float:
        sim = self.simulator
        if sim.started_wall is None or sim.finished_wall is None:
            return float('nan')
        return sim.k / max(sim.finished_wall - sim.started_wall, 1e-9)

    # ---- results --------------------------------------------------------------------------------------------------
    def time_series(self) -> TimeSeries:
        """Row k: state, reference and wrench stamped t_k, and the torque applied over [t_k, t_k+1) (the effort the
        simulator reports with state k+1; the command answering t_k in lockstep)."""
        if not self.collect:
            raise GraphError('this graph was built without a collector (collect=False)')
        steps = self.simulator.k
        rate = self.scenario.simulator['control_rate_hz']
        stamps = [step_stamp_ns(k, rate) for k in range(steps + 1)]
        if self.collector is not None:
            collector = self.collector
            states_by_ns, references, wrenches = collector.states, collector.references, collector.wrenches
            source = 'the collector missed messages'
        else:  # the nodes' own records of what they published
            log = self.simulator.series_log
            width = 3 * len(self.scenario.simulator['joint_names'])  # q, q', applied torque; then the force
            states_by_ns = {ns: row[:width] for ns, row in log.items()}
            wrenches = {ns: row[width:] for ns, row in log.items()}
            references = self.trajectory.sample_log
            source = 'the nodes did not publish'
        missing = {name: sum(ns not in table for ns in stamps[:steps]) for name, table in
                   (('joint states', states_by_ns), ('references', references), ('wrenches', wrenches))}
        if stamps[steps] not in states_by_ns:
            missing['final joint state'] = 1
        if any(missing.values()):
            raise GraphError(f'{source}: ' + ', '.join(f'{count} {name}' for name, count in missing.items()
                                                       if count))
        states = np.array([states_by_ns[ns] for ns in stamps])
        joints = len(self.scenario.simulator['joint_names'])
        linear = 2 if self.scenario.controller['task'] == 'planar_xy' else 3
        x = self.scenario.plant_model().tool_positions(states[:steps, :joints])[:, :linear]
        wall = self.scenario.plane_wall()
        return TimeSeries(
            name=self.scenario.name, mode=self.controller.mode, t=np.array(stamps[:steps]) / 1e9,
            q=states[:steps, :joints].copy(), dq=states[:steps, joints:2 * joints].copy(), x=x,
            x_d=np.array([references[ns][:linear] for ns in stamps[:steps]]),
            wrench=np.array([wrenches[ns][:linear] for ns in stamps[:steps]]),
            torque=states[1:, 2 * joints:3 * joints].copy(), h_hat=None, weights=None,
            wall_position_x=wall.point[0] if np.allclose(wall.normal, (1.0, 0.0, 0.0)) else float('nan'),
            wall_normal=tuple(wall.normal[:linear]))

    # ---- teardown -------------------------------------------------------------------------------------------------
    def close(self) -> None:
        if self.executor is not None:
            for node in self.nodes:
                if node not in self._detached:
                    self.executor.remove_node(node)
            self.executor.shutdown()
            self.executor = None
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes = []
        self.context.try_shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def save_scenario_beside_bag(config_path: Path, bag_dir: Path, engine: str | None = None) -> Path:
    """Copy the parameter file into the bag directory (fc-report reads the arm, the wall and the engine from it),
    with the engine the run used when --engine overrode the file's. rosbag2 reads only the files metadata.yaml
    lists, so the bag stays a valid bag."""
    target = bag_dir / 'scenario.yaml'
    if engine is None:
        shutil.copyfile(config_path, target)
        return target
    document = yaml.safe_load(Path(config_path).read_text())
    document.setdefault('simulator', {}).setdefault('ros__parameters', {})['engine'] = engine
    target.write_text(f'# {config_path} with simulator engine {engine} (fc-bringup --engine)\n'
                      + yaml.safe_dump(document, sort_keys=False))
    return target


def run_graph(config_path, duration=None, timing='lockstep', executor=DEFAULT_EXECUTOR, collect=True,
              extra_node_factories=(), timeout_sec=None) -> TimeSeries | None:
    """Run the scenario through the ROS graph in this process; the TimeSeries of what the topics carried
    (None with collect=False). Raises ConfigurationError on bad input and GraphError when the run fails."""
    with Graph(config_path, duration, timing, executor, collect, extra_node_factories) as graph:
        graph.run(timeout_sec)
        return graph.time_series() if collect else None


def summary(graph: Graph, series: TimeSeries | None) -> str:
    sim = graph.simulator
    text = (f'{graph.scenario.name}: {sim.timing}, {graph.controller.mode}, {sim.k} steps '
            f'({sim.k / graph.scenario.simulator["control_rate_hz"]:g} s) at {graph.steps_per_second:.0f} steps/s '
            f'({graph.executor_kind} executor)')
    if sim.timing == 'realtime':
        latency = sim.latency_stats_us()
        text += (f'; latency p50 {latency["p50"]:.0f} us, p99 {latency["p99"]:.0f} us, '
                 f'{sim.missed_cycles} missed cycles of {sim.ticks}')
    if series is not None:
        metrics = compute_metrics(series)
        text += (f'; peak contact force {metrics["peak_contact_force_n"]:.1f} N, tracking error at 0.1 s '
                 f'{metrics["tracking_error_at_0p1s_m"] * 1000:.2f} mm')
    if graph.controller.mode == 'adaptive':
        text += f'; peak |w| {graph.controller.core.peak_abs_weight:.2f}'
    return text


def parse_args(argv):
    parser = argparse.ArgumentParser(prog='fc-bringup', description=__doc__.splitlines()[0])
    parser.add_argument('config', type=Path, help='scenario parameter file (config/<scenario>.yaml)')
    parser.add_argument('--duration', type=float, default=None, help='override the simulator duration_s (s)')
    parser.add_argument('--timing', choices=TIMINGS, default=None, help='override the simulator timing')
    parser.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                        help=f'executor for all nodes (default: {DEFAULT_EXECUTOR}, the faster)')
    parser.add_argument('--log-level', choices=('debug', 'info', 'warn', 'error', 'fatal'), default=None,
                        help='ROS log level of all nodes (default: info)')
    parser.add_argument('--engine', choices=ENGINES, default=None,
                        help="override the simulator's plant engine (builtin or mujoco)")
    parser.add_argument('--record', type=Path, default=None, metavar='BAG_DIR',
                        help='record the loop topics into BAG_DIR (needs the recorder node)')
    return parser.parse_args(argv)


def bringup(args, out=None) -> tuple:
    """What ``fc-bringup`` does with its parsed arguments: (exit code, the Graph's figures). Benchmarks call this, so
    they measure the command as users run it (series, metrics and summary included), not a stripped loop."""
    out = sys.stdout if out is None else out
    if args.duration is not None and not args.duration > 0.0:
        raise UsageError(f'--duration must be > 0 s, got {args.duration:g}')
    load_scenario(args.config)  # validate before any ROS start-up
    if args.record is not None and args.record.exists():
        raise UsageError(f'{args.record} exists; the recorder never overwrites a bag: choose a new directory')
    if args.record is not None:
        args.record.parent.mkdir(parents=True, exist_ok=True)
    extra = [recorder_factory(args.record)] if args.record is not None else []
    overrides = [('engine', args.engine)] if getattr(args, 'engine', None) else []
    with Graph(args.config, args.duration, args.timing, args.executor, True, extra,
               simulator_overrides=overrides, log_level=args.log_level) as graph:
        gc.freeze()  # what start-up made is never scanned again: shorter collections inside the loop
        try:
            try:
                graph.run()
            except GraphError as error:
                print(f'fc-bringup: {error}', file=sys.stderr)
                return 1, {}
            print(summary(graph, graph.time_series()), file=out)
        finally:
            gc.unfreeze()
        sim = graph.simulator
        figures = {'steps': sim.k, 'steps_per_s': graph.steps_per_second, 'timing': sim.timing}
        if sim.timing == 'realtime':
            figures.update(latency_us=sim.latency_stats_us(), missed_cycles=sim.missed_cycles, ticks=sim.ticks,
                           command_timeouts=sim.command_timeouts, safe_steps=graph.controller.core.safe_steps,
                           latency_faults=graph.controller.core.latency_faults)
        write_errors = [r.write_error for r in graph.recorders() if getattr(r, 'write_error', '')]
    if args.record is not None:
        try:
            save_scenario_beside_bag(args.config, args.record, getattr(args, 'engine', None))
        except OSError as error:  # the disk that stopped the recorder may have no room for the scenario either
            write_errors.append(f'the scenario was not saved beside the bag: {error}')
        print(f'bag: {args.record}', file=out)
    if write_errors:  # the run went on to its end without the recorder: its figures above stand, the bag is short
        print(f'fc-bringup: recording stopped early, the run went on to its end: {"; ".join(write_errors)}',
              file=sys.stderr)
        return EXIT_RECORDING_FAILED, figures
    return 0, figures


@exits_cleanly
def main(argv=None) -> int:
    return bringup(parse_args(argv))[0]


if __name__ == '__main__':
    sys.exit(main())
