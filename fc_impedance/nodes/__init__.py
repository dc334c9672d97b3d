"""The ROS 2 layer: thin nodes over the pure core.

This module holds what every node and the bring-up share: the topic names, the executor choice, the spin loop and
``run_node``, the one ``main()`` of every node executable.

Executors (measured here, rclpy 7.1.6, bench/bench_ros.py): ``rclpy.experimental.events_executor.EventsExecutor``
runs the 1 kHz lockstep graph about 4.5x faster than the SingleThreadedExecutor in one process (about 5800 against
1250 steps/s) and 2x across processes (about 2000 against 900). But its ``spin()`` runs no callbacks at all in these
wheels (timers included), burns a core and ignores SIGINT and context shutdown, while ``spin_once`` and
``spin_until_future_complete`` work. Every loop here is therefore a ``spin_once`` loop (``spin_while``), or
``spin_until_future_complete`` where a future marks the end (the bring-up), whichever executor is chosen.
"""

import argparse
import gc
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from fc_impedance.core.errors import FcImpedanceError
from fc_impedance.core.parameters import ROS_BUILTIN_PARAMETERS, load_parameter_file
from fc_impedance.core.supervision import Throttle
from fc_impedance.stop import STOP, Stopped, TeardownWatchdog

JOINT_STATES_TOPIC = '/joint_states'
WRENCH_TOPIC = '/wall/wrench'
COMMAND_TOPIC = '/effort_controller/commands'
REFERENCE_TOPIC = '/reference'
CLOCK_TOPIC = '/clock'
#: Topics of the closed loop (what a collector or recorder subscribes to).
LOOP_TOPICS = (JOINT_STATES_TOPIC, WRENCH_TOPIC, REFERENCE_TOPIC, COMMAND_TOPIC)
#: The pacers' acknowledgements of a lockstep run (fc_sim.core.pacing; messages.progress_message).
PROGRESS_TOPIC = '/lockstep/progress'

EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'

#: Longest a spin_once waits before the loop re-checks its condition (s).
SPIN_PERIOD_S = 0.1
#: Longest teardown of a node's middleware (wall s; fc_impedance.stop.TeardownWatchdog): under the 15 s after which
#: ros2 launch sends SIGKILL, above the few seconds a loaded machine takes.
TEARDOWN_LIMIT_S = 8.0


class PublisherNames:
    """'N publisher(s): /a, /b' for a topic, from the graph, refreshed at most once a second, or ten times a second
    while discovery has not named every publisher yet (a new node's endpoint is often known a moment before its
    name). For the reports of a second publisher, which may come at the rate of a flood."""

    def __init__(self, node, topic: str):
        self._node, self._topic = node, topic
        self._text, self._named, self._queried = '', False, -float('inf')

    def describe(self) -> str:
        now = time.monotonic()
        if now - self._queried >= (1.0 if self._named else 0.1):
            self._queried = now
            names, self._named = [], True
            for info in self._node.get_publishers_info_by_topic(self._topic):
                if info.node_name == '_NODE_NAME_UNKNOWN_':
                    names.append('(a node discovery has not named yet)')
                    self._named = False
                else:
                    names.append(f"{info.node_namespace.rstrip('/')}/{info.node_name}")
            self._text = f"{len(names)} publisher(s): {', '.join(sorted(names)) or 'none known'}"
        return self._text


class LineThrottle(Throttle):
    """At most one log line per ``period_s`` of the wall clock, read here: rclpy's ``throttle_duration_sec`` inspects
    the caller's frame on every call (159 us a call here), which a flood of refused messages turns into the node's
    whole budget."""

    def ready(self) -> bool:
        return super().ready(time.monotonic())


def log_at(logger, level: str, text: str) -> None:
    """``text`` at ``level`` ('error', 'warn' or 'info'): the core's log callback for a node's logger. One call site
    per severity: rclpy refuses a call site whose severity changes between calls."""
    if level == 'error':
        logger.error(text)
    elif level == 'warn':
        logger.warning(text)
    else:
        logger.info(text)


def clock_now_ns(clock) -> int:
    """``clock.now().nanoseconds`` without the Time object rclpy builds around it (2.2 against 0.5 us here): for
    the paths that run per message. Same reading, the same guard on the clock's handle."""
    handle = clock.handle
    with handle:
        return handle.get_now().nanoseconds


def make_executor(kind: str = DEFAULT_EXECUTOR, context=None):
    """'events': the EventsExecutor (fast; use spin_once only); 'single': rclpy's SingleThreadedExecutor."""
    if kind == 'events':
        return EventsExecutor(context=context)
    if kind == 'single':
        return SingleThreadedExecutor(context=context)
    raise ValueError(f"unknown executor {kind!r}; choose one of {', '.join(EXECUTORS)}")


def spin_while(executor, keep_going, context=None, timeout_sec: float | None = None) -> bool:
    """spin_once until ``keep_going()`` is false, the context shuts down or ``timeout_sec`` (wall) passes.

    Returns True when ``keep_going()`` turned false, False on timeout or shutdown."""
    deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
    while keep_going():
        if context is not None and not context.ok():
            return False
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0.0:
                return False
            executor.spin_once(timeout_sec=min(SPIN_PERIOD_S, left))
        else:
            executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    return True


def parse_node_options(args, prog: str, description: str) -> argparse.Namespace:
    """The non-ROS options of a node executable (``prog [--executor events|single] --ros-args ...``)."""
    parser = argparse.ArgumentParser(prog=prog, description=description,
                                     epilog='ROS arguments follow --ros-args, e.g. --ros-args --params-file '
                                            'config/case1_hogan.yaml -p name:=value')
    parser.add_argument('--executor', choices=EXECUTORS, default=DEFAULT_EXECUTOR,
                        help=f'executor to spin with (default: {DEFAULT_EXECUTOR})')
    return parser.parse_args(remove_ros_args(args)[1:])


def params_files(args) -> list:
    """The ``--params-file FILE`` arguments inside the ``--ros-args ... [--]`` blocks of ``args``, in order."""
    files, in_ros_args, tokens = [], False, list(args)
    for index, token in enumerate(tokens):
        if token == '--ros-args':
            in_ros_args = True
        elif token == '--':
            in_ros_args = False
        elif in_ros_args and token == '--params-file' and index + 1 < len(tokens):
            files.append(tokens[index + 1])
    return files


def check_params_files(args) -> list:
    """Read each ``--params-file`` before rcl does: rcl's parser answers a missing file or a YAML error with a
    traceback. Returns the files as ``ParameterFile``; raises ConfigurationError with one line naming the file."""
    return [load_parameter_file(path) for path in params_files(args)]


def unknown_own_parameters(node, parameter_files) -> list:
    """Names in the node's own sections of the files (not ``/**``) that the node did not declare: typos, most likely,
    which ROS ignores silently."""
    own = set()
    for parameter_file in parameter_files:
        own.update(parameter_file.values_for(node.get_name())[1])
    return sorted(name for name in own if name not in ROS_BUILTIN_PARAMETERS and not node.has_parameter(name))


def _first_line(error) -> str:
    """rcl's message without the source locations it appends (', at /project/src/...')."""
    text = (str(error).splitlines() or [type(error).__name__])[0]
    return text.split(', at /')[0]


def _always(_node) -> bool:
    return True


def run_node(node_class, prog: str, description: str, args=None, *, keep_going=_always, at_end=None,
             before_teardown=None, exit_code=None, freeze_gc: bool = True) -> int:
    """The ``main()`` of every node executable (the Jazzy shape: init, spin, teardown in a ``finally``).

    ``node_class()`` builds the node (on rclpy's default context); the loop spins while the context is up, no stop
    was requested and ``keep_going(node)`` holds; ``at_end(node)`` runs after a loop that ended by itself (not by a
    signal); ``before_teardown(node)`` after the loop however it ended, before the middleware's teardown (what the
    node must finish: the recorder's bag); the teardown is bounded (TEARDOWN_LIMIT_S, TeardownWatchdog); the exit
    code is ``exit_code(node)`` (default 0). Bad input (an option, a parameter file, a parameter
    value): one line on stderr naming ``prog``, exit 2. ``freeze_gc``: what start-up made is never scanned again,
    which shortens the collections inside a real-time loop.

    SIGINT and SIGTERM (fc_impedance.stop): until ``rclpy.init`` the process exits 0 at once; from there the node's
    construction (``interruptible``), the loop, the waits of start-up (``STOP.check``) and ``wait_for_acks`` end,
    and the node is torn down in order. rclpy's
    own handlers stay out (SignalHandlerOptions.NO): they shut the context down at once, under a running executor,
    and a timer callback then publishes on an invalid context ('[FATAL] Exception in timers callback'), spin_once of
    the EventsExecutor raises 'RuntimeError: Unable to convert call argument', a final wait_for_all_acked raises."""
    stop = STOP.install()  # already, from the entry point (fc_impedance.executables), unless called directly
    args = sys.argv if args is None else list(args)
    try:
        parameter_files = check_params_files(args)
        options = parse_node_options(args, prog, description)  # argparse: usage and exit 2 on a bad option
    except FcImpedanceError as error:
        print(f'{prog}: {error}', file=sys.stderr, flush=True)
        return 2
    except RuntimeError as error:  # rcl's argument parser (RCLInvalidROSArgsError): a malformed --ros-args
        print(f'{prog}: bad ROS arguments: {_first_line(error)}', file=sys.stderr, flush=True)
        return 2
    stop.defer()
    watchdog = TeardownWatchdog(TEARDOWN_LIMIT_S, prog)
    try:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as error:  # rcl (RCLError): arguments it accepted above but cannot apply
            print(f'{prog}: cannot start ROS: {_first_line(error)}', file=sys.stderr, flush=True)
            return 2
        if stop.requested:
            return 0
        return _spin_node(node_class, prog, options, parameter_files, stop, keep_going, at_end, before_teardown,
                          exit_code, freeze_gc, watchdog)
    finally:
        watchdog.start()  # no-op when _spin_node started it
        rclpy.try_shutdown()
        watchdog.cancel()
        stop.ignore_from_now_on()


def _spin_node(node_class, prog, options, parameter_files, stop, keep_going, at_end, before_teardown, exit_code,
               freeze_gc, watchdog) -> int:
    node = executor = None
    try:
        with stop.interruptible():  # construction can take a second: a signal ends it at once (Stopped)
            node = node_class()
        unknown = unknown_own_parameters(node, parameter_files)
        if unknown:
            node.get_logger().warning(f"unknown parameter(s) in this node's section of the parameter file, "
                                      f"ignored: {', '.join(unknown)}")
        executor = make_executor(options.executor, node.context)
        executor.add_node(node)
        if freeze_gc:
            gc.freeze()
        spin_while(executor, lambda: not stop.requested and node.context.ok() and keep_going(node))
        if at_end is not None and not stop.requested and node.context.ok():
            at_end(node)
    except (Stopped, KeyboardInterrupt, ExternalShutdownException):
        pass  # a stop during a wait of start-up, a signal before the handlers, a shutdown from elsewhere: a normal end
    except (FcImpedanceError, ParameterException) as error:
        print(f'{prog}: {error}', file=sys.stderr, flush=True)
        return 2
    finally:
        try:
            if node is not None and before_teardown is not None:
                before_teardown(node)
        finally:
            watchdog.start(lambda: 0 if exit_code is None or node is None else exit_code(node))
            if executor is not None:
                executor.shutdown()
            if node is not None:
                node.destroy_node()
    return 0 if exit_code is None or node is None else exit_code(node)


def wait_for_acks(publishers, timeout_sec: float, stop=STOP, poll_sec: float = 0.05) -> bool:
    """True if every publisher's samples were acknowledged by its matched subscribers; each publisher in turn gets up
    to ``timeout_sec`` (wall), as ``wait_for_all_acked`` would. That call blocks in Fast DDS, where no signal handler
    runs, so it is made in slices of ``poll_sec``, and a stop request ends the wait (False) within one slice."""
    acknowledged = True
    for publisher in publishers:
        deadline = time.monotonic() + timeout_sec
        while not publisher.wait_for_all_acked(Duration(seconds=max(0.0, min(poll_sec, deadline - time.monotonic())))):
            if stop.requested:
                return False
            if time.monotonic() >= deadline:
                acknowledged = False
                break
    return acknowledged
