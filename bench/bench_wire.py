"""The loop's messages to and from bytes: the wire codecs against the readers and writers they replaced
(``fc_impedance/nodes/messages.py``, taken from the git history: the last commit that had it) and against rclpy's own
conversion, in one run.

    .venv/bin/python bench/bench_wire.py [--calls 20000] [--passes 7] [--clock cpu|wall]

Median µs per call over the passes, in CPU time of this process by default (on a shared host, the time other
processes take the core is not counted; ``--clock wall`` for perf_counter); the candidates of one row are timed in
turn within each pass, so a busy moment of the host weighs on all of them alike. No middleware: the functions are
called on bytes made here (the Panda's 7 joints, the paper's 2, a foreign gripper's states, the 3-D reference, a
7-joint command, a /clock tick). "rclpy" reads are ``deserialize_message`` plus the reading of the message object;
rclpy writes are ``serialize_message`` of a message whose fields were set from the same values.
"""

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from geometry_msgs.msg import WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory

from fc_impedance.nodes.wire import ClockCodec, CommandCodec, JointStateCodec, ReferenceCodec, WrenchCodec

ROOT = Path(__file__).resolve().parents[1]
OLD_PATH = 'fc_impedance/nodes/messages.py'


def _old_messages():
    """The module the codecs replaced, from the git history (it still imports: it needs only fc_impedance.core)."""
    git = ['git', '-C', str(ROOT)]
    deleted = subprocess.run([*git, 'rev-list', '-1', 'HEAD', '--', OLD_PATH], capture_output=True, text=True,
                             check=True).stdout.strip()
    source = subprocess.run([*git, 'show', f'{deleted}^:{OLD_PATH}'], capture_output=True, text=True,
                            check=True).stdout
    path = Path(tempfile.mkdtemp(prefix='bench_wire_')) / 'old_messages.py'
    path.write_text(source)
    spec = importlib.util.spec_from_file_location('old_messages', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


old = _old_messages()

PANDA = [f'panda_joint{i}' for i in range(1, 8)]
PAPER = ['joint1', 'joint2']


def _rows():
    """(label, {candidate: callable}) per benchmark row."""
    q, dq, tau = [0.1 * i for i in range(7)], [0.2 * i for i in range(7)], [0.3 * i for i in range(7)]
    rows = []
    for arm, names in (('7 joints', PANDA), ('2 joints', PAPER)):
        n = len(names)
        qn, dqn, taun = q[:n], dq[:n], tau[:n]
        codec = JointStateCodec(names)
        old_writer = old.JointStateVectorWriter(names) if n != 2 else old.JointStateWriter(names)
        old_fill = ((lambda w=old_writer, q=qn, dq=dqn, tau=taun: w.fill(1, q, dq, tau)) if n != 2
                    else (lambda w=old_writer: w.fill(1, q[0], q[1], dq[0], dq[1], tau[0], tau[1])))
        msg = JointState(name=list(names))

        def rclpy_write(msg=msg, q=qn, dq=dqn, tau=taun):
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, 1
            msg.position, msg.velocity, msg.effort = q, dq, tau
            return serialize_message(msg)
        rows.append((f'JointState write, {arm}', {
            'wire': lambda codec=codec, q=qn, dq=dqn, tau=taun: codec.write(1, q, dq, tau),
            'messages.py': old_fill, 'rclpy': rclpy_write}))
        raw = codec.write(1, qn, dqn, taun)
        screen, reader = old.JointStateScreen(names), old.JointStateReader(names)
        rows.append((f'JointState read, {arm}', {
            'wire': lambda codec=codec, raw=raw: codec.read(raw),
            'messages.py': lambda screen=screen, raw=raw: screen.read(raw),
            'rclpy': lambda codec=codec, raw=raw: codec.read_message(deserialize_message(raw, JointState))}))
        rows.append((f'JointState names_present + stamp_ns + read, {arm}', {
            'wire': lambda codec=codec, raw=raw: (codec.names_present(raw), codec.stamp_ns(raw), codec.read(raw)),
            'messages.py': lambda screen=screen, raw=raw: (screen.names_present(raw), screen.stamp_ns(raw),
                                                           screen.read(raw))}))
        if n == 7:
            other = JointStateCodec(list(reversed(names)) + ['extra']).write(2, [0.5] * 8, [0.6] * 8, [0.7] * 8)
            flip = [raw, other]

            def alternate(read, flip=flip):  # a second sender of the same joints: the layouts alternate
                flip.reverse()
                return read(flip[0])
            rows.append((f'JointState read, two senders alternating, {arm}', {
                'wire': lambda codec=codec: alternate(codec.read),
                'messages.py': lambda screen=screen: alternate(screen.read)}))

            def first_message(codec=codec, raw=raw):  # the layout cache emptied (the setter does): a walk
                codec.allow_extra_joints = True
                return codec.read(raw)
            rows.append((f'JointState read, a new layout each time, {arm}', {'wire': first_message}))
        message = deserialize_message(raw, JointState)
        rows.append((f'JointState read_message, {arm}', {
            'wire': lambda codec=codec, message=message: codec.read_message(message),
            'messages.py': lambda reader=reader, message=message: reader.read_checked_vectors(message)}))
    codec, screen = JointStateCodec(PANDA), old.JointStateScreen(PANDA)
    codec.read(codec.write(1, q, dq, tau))
    screen.read(codec.write(1, q, dq, tau))
    gripper = JointStateCodec(['gripper_left', 'gripper_right']).write(1, q[:2], dq[:2], tau[:2])
    rows.append(('names_present, a foreign gripper state', {
        'wire': lambda: codec.names_present(gripper), 'messages.py': lambda: screen.names_present(gripper)}))
    rows.append(('stamp_ns from the bytes', {'wire': lambda: codec.stamp_ns(gripper),
                                             'messages.py': lambda: screen.stamp_ns(gripper)}))

    reference = ReferenceCodec('panda_link0')
    old_reference = old.PoseReferenceWriter('panda_link0')
    pose = ((0.5, 0.0, 0.4), (1.0, 0.0, 0.0, 0.0), (0.1, 0.1, 0.1), (0.2, 0.2, 0.2))
    rows.append(('reference write', {'wire': lambda: reference.write(1, *pose),
                                     'messages.py': lambda: old_reference.fill(1, *pose)}))
    raw = reference.write(1, *pose)
    old_screen = old.ReferenceScreen()
    old_screen.learn(deserialize_message(raw, MultiDOFJointTrajectory), raw)
    rows.append(('reference read', {
        'wire': lambda: reference.read(raw), 'messages.py': lambda: old_screen.read(raw),
        'rclpy': lambda: reference.read_message(deserialize_message(raw, MultiDOFJointTrajectory))}))

    wrench, old_wrench = WrenchCodec('panda_link0'), old.WrenchVectorWriter('panda_link0')
    rows.append(('wrench write', {'wire': lambda: wrench.write(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0)),
                                  'messages.py': lambda: old_wrench.fill(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))}))
    raw_wrench = wrench.write(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    rows.append(('wrench read', {
        'wire': lambda: wrench.read(raw_wrench),
        'rclpy': lambda: WrenchCodec.read_message(deserialize_message(raw_wrench, WrenchStamped))}))

    command, old_command = CommandCodec(7), old.CommandWriter(7)
    command_msg = Float64MultiArray()

    def rclpy_command():
        command_msg.layout.dim = [MultiArrayDimension(label=f'effort@stamp_ns:{1:019d}', size=7, stride=7)]
        command_msg.data = tau
        return serialize_message(command_msg)
    rows.append(('command write, 7 joints', {'wire': lambda: command.write(1, tau),
                                             'messages.py': lambda: old_command.fill(1, tau), 'rclpy': rclpy_command}))
    raw_command = command.write(1, tau)
    rows.append(('command read, 7 joints', {
        'wire': lambda: command.read(raw_command), 'messages.py': lambda: old.read_serialized_command(raw_command),
        'rclpy': lambda: command.read_message(deserialize_message(raw_command, Float64MultiArray))}))

    clock, old_clock = ClockCodec(), old.ClockWriter()
    rows.append(('clock write', {'wire': lambda: clock.write(1), 'messages.py': lambda: old_clock.fill(1)}))
    tick = clock.write(1)
    rows.append(('clock read', {'wire': lambda: clock.read(tick), 'messages.py': lambda: old.read_clock_ns(tick),
                                'rclpy': lambda: clock.read_message(deserialize_message(tick, Clock))}))
    return rows


def _per_call_us(call, calls: int, clock) -> float:
    start = clock()
    for _ in range(calls):
        call()
    return (clock() - start) / calls * 1e6


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--calls', type=int, default=20000)
    parser.add_argument('--passes', type=int, default=7)
    parser.add_argument('--clock', choices=('cpu', 'wall'), default='cpu')
    args = parser.parse_args(argv)
    clock = time.process_time if args.clock == 'cpu' else time.perf_counter
    rows = _rows()
    print(f'bench_wire: µs per call ({args.clock} time), median of {args.passes} passes of {args.calls} calls')
    print(f'  {"":52} {"wire":>7} {"messages.py":>12} {"rclpy":>7}  wire / messages.py')
    for label, candidates in rows:
        times = {name: [] for name in candidates}
        for _ in range(args.passes):
            for name, call in candidates.items():
                times[name].append(_per_call_us(call, args.calls, clock))
        median = {name: statistics.median(values) for name, values in times.items()}
        cells = [f'{median[name]:7.2f}' if name in median else f'{"-":>7}' for name in ('wire', 'messages.py', 'rclpy')]
        ratio = f'{median["wire"] / median["messages.py"]:5.2f}' if 'messages.py' in median else ''
        print(f'  {label:52} {cells[0]} {cells[1]:>12} {cells[2]}  {ratio}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
