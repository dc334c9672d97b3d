"""Three processes in real time, as a robot driver and this controller run on a real arm.

``run_trial`` starts the console scripts simulator, trajectory and impedance_controller (and, for a delay, a
fault_injector between /joint_states and the controller) with ``timing: realtime``, listens to /joint_states,
/reference, /wall/wrench and both ~/status topics from this process, and returns the figures: whether the controller
went to its safe state (and when), its state ages, the simulator's latency and missed cycles, the peak contact force
and the tracking error outside contact. Every process it starts is stopped (SIGINT, then kill) before it returns.
Used by test/test_realtime_processes.py (short runs) and bench/bench_realtime_processes.py (60 s).
"""

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.nodes import JOINT_STATES_TOPIC, REFERENCE_TOPIC, WRENCH_TOPIC, make_executor, spin_while
from fc_impedance.nodes.qos import REFERENCE_QOS, STATUS_QOS, WRENCH_QOS
from fc_impedance.nodes.wire import JointStateCodec, ReferenceCodec, WrenchCodec
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

BIN = Path(sys.executable).parent


class TrialListener(Node):
    """What the run carried, for the figures: states, references, wrenches, and both statuses (latest)."""

    def __init__(self, joint_names, context, listen_states: bool = True):
        super().__init__('process_trial_listener', context=context)
        self._reader = JointStateCodec(joint_names)
        self._reference_reader = ReferenceCodec()
        self.states, self.references, self.forces = {}, {}, {}
        self.arrivals = []  # (monotonic s, stamp ns) of each state, for rates over a window
        self.steps_seen = []  # (monotonic s, step) from the simulator's status
        self.simulator_status, self.controller_status = {}, {}
        # A reader queue of 10 s of states: what reached the listener is not dropped when it falls behind.
        deep = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10_000, reliability=ReliabilityPolicy.RELIABLE)
        if listen_states:
            self.create_subscription(JointState, JOINT_STATES_TOPIC, self._on_state, deep)
            self.create_subscription(MultiDOFJointTrajectory, REFERENCE_TOPIC, self._on_reference, REFERENCE_QOS)
            self.create_subscription(WrenchStamped, WRENCH_TOPIC, self._on_wrench, WRENCH_QOS)
        # else a benchmark: no fourth consumer of the 1 kHz streams on two cores; the rate comes from the
        # simulator's status (its step, twice a second)
        self.create_subscription(DiagnosticStatus, '/simulator/status', self._on_simulator, STATUS_QOS)
        self.create_subscription(DiagnosticStatus, '/impedance_controller/status', self._on_controller, STATUS_QOS)

    def progress(self) -> int:
        """Steps the run has made as far as this listener knows (its states, else the simulator's status)."""
        return max(len(self.states), self.steps_seen[-1][1] if self.steps_seen else 0)

    def commands_counted(self) -> int:
        """The controller's count of commands in the last status that reached this listener (-1 before one)."""
        count = self.controller_status.get('steps', '')
        return int(count) if count.isdigit() else -1

    def _on_state(self, msg):
        try:
            ns, (q1, q2), _ = self._reader.read_message(msg)
        except FcImpedanceError:
            return
        if ns not in self.states:  # the first for a stamp: the simulator's (a flood comes later)
            self.states[ns] = (q1, q2)
            self.arrivals.append((time.monotonic(), ns))

    def _on_reference(self, msg):
        ns, _, sample, *_ = self._reference_reader.read_message(msg)
        self.references[ns] = sample[:2]

    def _on_wrench(self, msg):
        ns, _, (fx, *_) = WrenchCodec.read_message(msg)
        self.forces[ns] = fx

    def _on_simulator(self, msg):
        self.simulator_status = {value.key: value.value for value in msg.values}
        step = self.simulator_status.get('step', '')
        if step.isdigit() and self.simulator_status.get('state') == 'running':
            self.steps_seen.append((time.monotonic(), int(step)))

    def _on_controller(self, msg):
        self.controller_status = {value.key: value.value for value in msg.values}
        self.controller_status['_level'] = int.from_bytes(msg.level, 'little') if isinstance(msg.level, bytes) \
            else int(msg.level)
        self.controller_status['_message'] = msg.message


def _start(name, args, log_dir, prefix=(), script=True):
    """Start console script ``name`` (or, ``script`` false, the command ``prefix`` alone) logging to log_dir."""
    log = open(Path(log_dir) / f'{name}.log', 'w')  # noqa: SIM115 (closed in stop_processes)
    command = [*prefix, str(BIN / name), *args] if script else [*prefix, *args]
    process = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    process.log = log
    process.log_path = Path(log_dir) / f'{name}.log'
    return process


def stop_processes(processes, timeout_s: float = 15.0, group: bool = False, resume: bool = False) -> None:
    """SIGINT to each process still running (``group``: to its process group, for processes started in a session
    of their own; ``resume``: SIGCONT first, for one that was stopped), then wait for all of them (SIGKILL after
    ``timeout_s``); the log a process was started with (its ``log`` attribute, if any) is closed."""
    def send(process, number):
        os.killpg(process.pid, number) if group else process.send_signal(number)
    for process in processes:
        if process.poll() is None:
            if resume:
                send(process, signal.SIGCONT)
            send(process, signal.SIGINT)
    for process in processes:
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            send(process, signal.SIGKILL)
            process.wait()
        if getattr(process, 'log', None) is not None:
            process.log.close()


def _listen(joint_names, listen_states: bool = True):
    """(context, TrialListener, executor) of this process, on a context of their own."""
    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    listener = TrialListener(joint_names, context, listen_states)
    executor = make_executor('events', context)
    executor.add_node(listener)
    return context, listener, executor


#: How long (s) the listener may take, after the simulator's exit, to read the controller's count of commands.
END_WAIT_S = 60.0


def _wait_for_the_end(executor, listener, simulator, context, limit: float, final_step: int | None = None):
    """(the simulator ended within ``limit`` s, the controller's last status) once the last messages reached the
    listener. A listener on a busy machine can be seconds behind (a flood of states in front of the statuses: 10 s
    and more at load 13), and what the simulator published just before its exit may never reach it (its writer is
    gone). In lockstep (``final_step``: the step of the final state) the controller answers every state and is still
    running, so the end is a condition: a controller status that counts a command for every step through
    ``final_step``. In real time a state may go unanswered: a 0.5 s pause."""
    finished = spin_while(executor, lambda: simulator.poll() is None, context, limit)
    spin_while(executor, lambda: listener.simulator_status.get('state') not in ('finished', 'failed'), context, 10.0)
    if final_step is not None:
        spin_while(executor, lambda: listener.commands_counted() <= final_step, context, END_WAIT_S)
    else:
        spin_while(executor, lambda: False, context, 0.5)
    return finished, dict(listener.controller_status)


def _close(executor, listener, context) -> None:
    executor.shutdown()
    listener.destroy_node()
    context.try_shutdown()


def run_trial(config, duration_s: float, log_dir, delay_steps: int = 0, delay_from_s: float = 1.0,
              priority: int = 0, lookahead: int = 5, timeout_s: float | None = None) -> dict:
    """Run ``config`` for ``duration_s`` (wall = sim) in three processes in real time; the figures (see module)."""
    config = Path(config)
    scenario = load_scenario(config)
    joint_names = scenario.simulator['joint_names']
    ros_args = ['--ros-args', '--params-file', str(config)]
    rt = ['-p', f'realtime.sched_priority:={priority}'] if priority else []
    # A real-time loop acts on what it reads: a second source of the joints is a fault (safe state), as on a real arm.
    controller_args = [*ros_args, *rt, '-p', 'impedance_controller:joint_states.second_source:=fault']
    processes = []
    if delay_steps:  # the controller reads the injector's delayed copy of /joint_states
        controller_args += ['-r', f'{JOINT_STATES_TOPIC}:={JOINT_STATES_TOPIC}_faulty']
    context, listener, executor = _listen(joint_names)
    started = time.monotonic()
    try:
        processes.append(_start('impedance_controller', controller_args, log_dir))
        # Off the state -> command path: the reference for t_k is at the controller several periods ahead.
        processes.append(_start('trajectory', [*ros_args, *rt, '-p', f'trajectory:lookahead_steps:={lookahead}'],
                                log_dir))
        if delay_steps:
            processes.append(_start('fault_injector', [
                *ros_args, '-p', 'stream:=joint_states', '-p', f'delay_steps:={delay_steps}', '-p',
                f'start_s:={delay_from_s}', '-p', 'lockstep_hold:=false'], log_dir,
                # test equipment on the state path: as real-time as the nodes (it has no scheduling option)
                prefix=('chrt', '-f', str(priority)) if priority else ()))
        subscribers = 2  # this listener and the controller (or the injector in front of it)
        simulator = _start('simulator', [*ros_args, '-p', f'simulator:duration_s:={float(duration_s)}', '-p',
                                         'simulator:timing:=realtime', '-p',
                                         f'simulator:wait_for_subscribers:={subscribers}', *rt], log_dir)
        processes.append(simulator)
        limit = timeout_s if timeout_s is not None else duration_s * 3 + 90
        finished, controller_status = _wait_for_the_end(executor, listener, simulator, context, limit)
    finally:
        stop_processes(processes)
        _close(executor, listener, context)
    return _figures(scenario, listener, controller_status, finished, simulator, time.monotonic() - started,
                    delay_steps, delay_from_s)


#: The flood's rate is measured from this long (s) after it began (or, without one, after the same start).
FLOOD_SETTLE_S = 0.3


def run_flood_trial(config, duration_s: float, log_dir, flood: str | None = None, flood_rate: float = 8000.0,
                    flood_from_s: float = 0.2, timeout_s: float = 180.0, listen_states: bool = True,
                    controller_args=(), flood_topic: str = JOINT_STATES_TOPIC) -> dict:
    """The three processes in lockstep for ``duration_s`` of sim time, with (``flood``: a state_flood stamp kind) or
    without a flood of foreign joint states from a fourth process (started first, flooding from sim time
    ``flood_from_s``). Figures: steps/s (the simulator's, over the whole run, and from this listener over the flood's
    window), the controller's counts of what it refused, the flood's count, and the largest difference of the states
    from the offline run's (``listen_states``; else no states are compared)."""
    config = Path(config)
    scenario = load_scenario(config)
    joint_names = scenario.simulator['joint_names']
    ros_args = ['--ros-args', '--params-file', str(config)]
    context, listener, executor = _listen(joint_names, listen_states)
    processes, flooder = [], None
    try:
        if flood:  # first: its imports and discovery take seconds; it waits for /clock to reach flood_from_s
            subscribers = '2' if listen_states else '1'
            if flood_topic != JOINT_STATES_TOPIC:  # nobody listens there: a subscriber of our own, to start
                listener.create_subscription(JointState, flood_topic, lambda _msg: None, 10)
                subscribers = '1'
            flood_args = ['--rate', f'{flood_rate:g}', '--stamps', flood, '--subscribers', subscribers,
                          '--topic', flood_topic, '--from-clock', f'{flood_from_s:g}']
            flooder = _start('state_flood', flood_args, log_dir,
                             prefix=(sys.executable, '-m', 'fc_impedance.tools.state_flood'), script=False)
            processes.append(flooder)
        processes.append(_start('impedance_controller', [*ros_args, *controller_args], log_dir))
        processes.append(_start('trajectory', ros_args, log_dir))
        if flooder is not None:  # the run starts once the flood can reach the controller
            spin_while(executor, lambda: 'state_flood: ready' not in flooder.log_path.read_text()
                       and flooder.poll() is None, context, timeout_s)
        waits_for = 2 if listen_states else 1  # the controller (and this listener)
        simulator = _start('simulator', [*ros_args, '-p', f'simulator:duration_s:={float(duration_s)}', '-p',
                                         f'simulator:wait_for_subscribers:={waits_for}'], log_dir)
        processes.append(simulator)
        from_step = flood_from_s * scenario.simulator['control_rate_hz']
        spin_while(executor, lambda: listener.progress() < from_step and simulator.poll() is None,
                   context, timeout_s)
        window_from = time.monotonic() + FLOOD_SETTLE_S  # without a flood: as long after the same step
        final_step = round(duration_s * scenario.simulator['control_rate_hz'])
        finished, controller = _wait_for_the_end(executor, listener, simulator, context, timeout_s, final_step)
    finally:
        stop_processes(processes)
        _close(executor, listener, context)
    scenario.simulator['duration_s'] = float(duration_s)
    offline = run_scenario(scenario)
    rate = scenario.simulator['control_rate_hz']
    differences = [abs(listener.states[round(k * 1e9 / rate)][j] - offline.q[k][j])
                   for k in range(len(offline.q)) if listen_states and round(k * 1e9 / rate) in listener.states
                   for j in range(2)]
    text = flooder.log_path.read_text() if flooder else ''
    sent = text.split('state_flood: sent ')[-1].split(' ')[0] if flooder else '0'
    if 'flooding from monotonic ' in text:
        window_from = float(text.split('flooding from monotonic ')[1].split(' ')[0]) + FLOOD_SETTLE_S
    window = [(wall, step) for wall, step in listener.steps_seen if wall >= window_from]
    rate_in_window = ((window[-1][1] - window[0][1]) / max(window[-1][0] - window[0][0], 1e-9)
                      if len(window) > 2 else math.nan)
    sim = listener.simulator_status
    return {
        'flood': flood or 'none', 'flood_rate_hz': flood_rate if flood else 0.0, 'finished': finished,
        'simulator_state': sim.get('state'), 'simulator_exit': simulator.returncode,
        'steps': int(sim.get('step', -1)), 'steps_per_s': float(sim.get('steps_per_s', 'nan')),
        'steps_per_s_in_window': round(rate_in_window, 1), 'window_s': round(window[-1][0] - window[0][0], 2)
        if len(window) > 2 else 0.0,
        'flood_sent': int(sent) if sent.isdigit() else -1,
        'controller_steps': int(controller.get('steps', -1)),
        'second_source_states': int(controller.get('second_source_states', -1)),
        'stamp_back': int(controller.get('rejected_stamp_back', -1)),
        'foreign_states': int(controller.get('foreign_states', -1)),
        'controller_level': controller.get('_level'), 'controller_fault': controller.get('fault', ''),
        'safe_steps': int(controller.get('safe_steps', -1)), 'states_seen': len(listener.states),
        'max_state_difference_rad': max(differences, default=math.nan),
        'load_average': os.getloadavg()[0],
    }


def _figures(scenario, listener, controller, finished, simulator, wall_s, delay_steps, delay_from_s) -> dict:
    arm = scenario.plant_model()  # the paper's arm (these trials run its scenarios)
    wall_x = scenario.simulator['wall.point'][0]
    errors = []
    for ns, (q1, q2) in listener.states.items():
        reference = listener.references.get(ns)
        if reference is None or ns < 200_000_000:  # after the transient (metrics: free space after 0.2 s)
            continue
        x, y = arm.kinematics_scalars(q1, q2, 0.0, 0.0)[:2]
        if x < wall_x and reference[0] < wall_x:  # free space
            errors.append(math.hypot(x - reference[0], y - reference[1]))
    sim = listener.simulator_status
    log = simulator.log_path.parent / 'impedance_controller.log'
    text = log.read_text() if log.exists() else ''
    faults = [line for line in text.splitlines() if 'safe state' in line and 'ERROR' in line]
    return {
        'duration_s': float(sim.get('sim_time_s', 'nan')), 'wall_s': round(wall_s, 1), 'finished': finished,
        'simulator_state': sim.get('state'), 'simulator_exit': simulator.returncode,
        'latency_faults': int(controller.get('latency_faults', -1)),
        'safe_steps': int(controller.get('safe_steps', -1)),
        'controller_steps': int(controller.get('steps', -1)),
        'max_state_age_ms': float(controller.get('max_state_age_ms', 'nan')),
        'late_states': int(controller.get('late_states', -1)),
        'skipped_steps': int(controller.get('skipped_steps', -1)),
        'first_fault': faults[0].split(']: ', 1)[-1] if faults else '',
        'latency_p50_us': float(sim.get('latency_p50_us', 'nan')),
        'latency_p99_us': float(sim.get('latency_p99_us', 'nan')),
        'latency_max_us': float(sim.get('latency_max_us', 'nan')),
        'missed_cycles': int(sim.get('missed_cycles', -1)), 'ticks': int(sim.get('ticks', -1)),
        'command_timeouts': int(sim.get('command_timeouts', -1)),
        'peak_contact_force_n': max(listener.forces.values(), default=math.nan),
        'contact_states': sum(force > 0.0 for force in listener.forces.values()),
        'free_space_rms_error_mm': float(np.sqrt(np.mean(np.square(errors)))) * 1e3 if errors else math.nan,
        'states_seen': len(listener.states), 'delay_steps': delay_steps, 'delay_from_s': delay_from_s,
        'load_average': os.getloadavg()[0],
    }
