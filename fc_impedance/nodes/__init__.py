"""The ROS 2 layer: thin nodes over the pure core (design.md § 3 is the contract).

This module holds what every node and the bring-up share: the topic names, the executor choice and the spin loop.

Executors (measured here, rclpy 7.1.6, bench/bench_ros.py): ``rclpy.experimental.events_executor.EventsExecutor``
runs the 1 kHz lockstep graph about 4.5x faster than the SingleThreadedExecutor in one process (about 5800 against
1250 steps/s) and 2x across processes (about 2000 against 900). But its ``spin()`` runs no callbacks at all in these
wheels (timers included), burns a core and ignores SIGINT and context shutdown, while ``spin_once`` and
``spin_until_future_complete`` work. Every loop here is therefore a ``spin_once`` loop (``spin_while``), or
``spin_until_future_complete`` where a future marks the end (the bring-up), whichever executor is chosen.
"""

import argparse
import time

from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental.events_executor import EventsExecutor
from rclpy.utilities import remove_ros_args

JOINT_STATES_TOPIC = '/joint_states'
WRENCH_TOPIC = '/wall/wrench'
COMMAND_TOPIC = '/effort_controller/commands'
REFERENCE_TOPIC = '/reference'
CLOCK_TOPIC = '/clock'
#: Topics of the closed loop (what a collector or recorder subscribes to).
LOOP_TOPICS = (JOINT_STATES_TOPIC, WRENCH_TOPIC, REFERENCE_TOPIC, COMMAND_TOPIC)

EXECUTORS = ('events', 'single')
DEFAULT_EXECUTOR = 'events'

#: Longest a spin_once waits before the loop re-checks its condition (s).
SPIN_PERIOD_S = 0.1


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
