"""Recorder faults through real processes: a full disk, unwritable outputs, and no loss at the start of a run.

The graph is the real one (simulator, trajectory, impedance_controller and recorder executables, case1_force_cancel,
lockstep, the simulator waiting for two /joint_states subscribers: controller and recorder). What was published is
known exactly in lockstep: one state, wrench, /clock and command per step, steps 0..N. The bag is read back with
rosbags' AnyReader (fc_impedance.bags.reader) and, for the sealed bag, with the mcap library too.

The full disk is a real one: a tmpfs mounted with a small size (as root), so the writer gets ENOSPC from the kernel.
The same test also runs with a file-size limit in the recorder process (RLIMIT_FSIZE, SIGXFSZ ignored; the only
variant without root): the kernel answers the write that crosses the limit with EFBIG, the same failure of write(2)
at the same point of the writer, handled by the same path (there the reserve frees nothing; truncating the cut-off
chunk makes the room). Each test prints what it measured.
"""

import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from fc_impedance.bags.reader import read_bag
from fc_impedance.nodes.recorder_node import PACED_STREAMS
from fc_impedance.tools.process_trial import stop_processes

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'

BIN = Path(sys.executable).parent
CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'case1_force_cancel.yaml'
ROS_ARGS = ['--ros-args', '--params-file', str(CONFIG)]
IS_ROOT = os.geteuid() == 0
RUN_TIMEOUT_S = 240.0
MS = 1_000_000


def _start(name, args, log_dir, preexec_fn=None):
    log = open(Path(log_dir) / f'{name}.log', 'w')  # noqa: SIM115 (closed in _stop_all)
    process = subprocess.Popen([str(BIN / name), *args], stdout=log, stderr=subprocess.STDOUT, text=True,
                               start_new_session=True, preexec_fn=preexec_fn)
    process.log, process.name = log, name
    return process


def _stop_all(processes):
    """SIGINT to each process group still running, then wait; kill what does not end."""
    stop_processes(processes, timeout_s=30.0, group=True)


def _log(log_dir, name) -> str:
    return (Path(log_dir) / f'{name}.log').read_text()


def _run_graph(log_dir, duration_s, recorder_args, recorder_first=True, recorder_preexec=None):
    """The four processes; returns {name: exit code} once the simulator ended (the others are then stopped)."""
    processes = []
    try:
        if recorder_first:
            recorder = _start('recorder', [*ROS_ARGS, *recorder_args], log_dir, recorder_preexec)
            processes.append(recorder)
        processes.append(_start('impedance_controller', ROS_ARGS, log_dir))
        processes.append(_start('trajectory', ROS_ARGS, log_dir))
        simulator = _start('simulator', [*ROS_ARGS, '-p', f'simulator:duration_s:={duration_s}',
                                         '-p', 'simulator:wait_for_subscribers:=2'], log_dir)
        processes.append(simulator)
        if not recorder_first:  # the order that lost 36-38 messages per topic before the start gate
            recorder = _start('recorder', [*ROS_ARGS, *recorder_args], log_dir, recorder_preexec)
            processes.append(recorder)
        simulator.wait(timeout=RUN_TIMEOUT_S)
    finally:
        _stop_all(processes)
    return {process.name: process.returncode for process in processes}


def _steps(data, topic):
    """Step numbers carried by the recorded messages of ``topic`` (1 kHz stamps; /clock; command order)."""
    series = data[topic]
    if topic == '/clock':
        return series.field(lambda m: (m.clock.sec * 1_000_000_000 + m.clock.nanosec) // MS, dtype=np.int64)
    if topic == '/effort_controller/commands':
        return np.arange(len(series))
    return series.header_stamps_ns() // MS


STEP_TOPICS = ('/joint_states', '/wall/wrench', '/clock', '/reference')


@pytest.mark.parametrize('recorder_first', [False, True], ids=['recorder-started-last', 'recorder-started-first'])
def test_nothing_is_lost_at_the_start_when_the_simulator_waits_for_the_recorder(tmp_path, recorder_first):
    duration_s = 1.0
    steps = int(duration_s * 1000)
    bag = tmp_path / 'bag'
    codes = _run_graph(tmp_path, duration_s, ['-p', f'output:={bag}'], recorder_first)
    assert codes['simulator'] == 0, _log(tmp_path, 'simulator')
    assert codes['recorder'] == 0, _log(tmp_path, 'recorder')
    data = read_bag(bag)
    recorded = {topic: len(np.unique(_steps(data, topic))) for topic in STEP_TOPICS}
    recorded['/effort_controller/commands'] = len(data['/effort_controller/commands'])
    print(f'\n{"recorder last" if not recorder_first else "recorder first"}: published steps 0..{steps} '
          f'({steps + 1} per topic, references to {steps + 1}); recorded distinct steps {recorded}')
    for topic in ('/joint_states', '/wall/wrench', '/clock'):
        np.testing.assert_array_equal(np.unique(_steps(data, topic)), np.arange(steps + 1), err_msg=topic)
    assert set(range(steps + 1)) <= set(_steps(data, '/reference').tolist())
    assert recorded['/effort_controller/commands'] >= steps  # one command per step applied
    log = _log(tmp_path, 'recorder')
    assert 'the middleware lost' not in log and 'Traceback' not in log, log


def _full_disk(tmp_path, size_kib, method):
    """(output directory on a disk of size_kib, preexec_fn for the recorder, how, cleanup)."""
    if method == 'tmpfs':
        mount = tmp_path / 'disk'
        mount.mkdir()
        subprocess.run(['mount', '-t', 'tmpfs', '-o', f'size={size_kib}k', 'tmpfs', str(mount)], check=True)
        return mount / 'bag', None, f'tmpfs of {size_kib} KiB (ENOSPC)', \
            lambda: subprocess.run(['umount', str(mount)], check=True)
    limit = size_kib * 1024

    def limit_file_size():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    return tmp_path / 'bag', limit_file_size, f'RLIMIT_FSIZE of {size_kib} KiB (EFBIG)', lambda: None


@pytest.mark.parametrize('method', [
    pytest.param('tmpfs', marks=pytest.mark.skipif(not IS_ROOT, reason='mounting a tmpfs needs root')), 'fsize'])
def test_a_full_disk_stops_the_recording_with_one_line_and_leaves_a_bag_rosbags_opens(tmp_path, method):
    duration_s = 4.0
    steps = int(duration_s * 1000)
    # Uncompressed, about 0.75 KiB a step, written in chunks of 1 MiB: the first chunk fits beside the writer's
    # reserve (128 KiB), the second, at about step 2800, does not.
    bag, preexec, how, cleanup = _full_disk(tmp_path, 1536, method)
    try:
        codes = _run_graph(tmp_path, duration_s, ['-p', f'output:={bag}', '-p', 'compression:=none'],
                           recorder_preexec=preexec)
        log = _log(tmp_path, 'recorder')
        errors = [line for line in log.splitlines() if 'ERROR' in line or 'FATAL' in line]
        data = read_bag(bag)  # rosbags AnyReader, from the metadata.yaml the recorder wrote
        info = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
        with (bag / f'{bag.name}.mcap').open('rb') as stream:
            mcap_messages = sum(1 for _ in make_reader(stream).iter_messages())
        on_disk = sum(f.stat().st_size for f in bag.iterdir())
        counts = {topic: len(data[topic]) for topic in data}
    finally:
        cleanup()
    print(f'\nfull disk by {how}: exit codes {codes}; published steps 0..{steps} per topic; recorded {counts} '
          f'({info["message_count"]} in metadata.yaml, {mcap_messages} read by the mcap library), '
          f'{on_disk} bytes on disk; error line: {errors}')
    assert codes['recorder'] == 3, log
    assert codes['simulator'] == 0 and codes['impedance_controller'] == 0 and codes['trajectory'] == 0
    # One 'recording stopped' line; the only other ERROR lines a run may log are losses the middleware reported.
    stopped = [line for line in errors if 'recording stopped' in line]
    assert len(stopped) == 1 and 'Traceback' not in log, log
    assert ('(ENOSPC)' if method == 'tmpfs' else '(EFBIG)') in stopped[0]
    assert all('the middleware lost' in line for line in errors if line not in stopped), errors
    # While it records, the recorder paces the lockstep run: none of the step streams lost a message before the
    # disk was full (a wall-clock stream, a node's ~/status, may lose some on a busy machine).
    until_stopped = log.split(stopped[0])[0]
    lost_steps = [line for line in until_stopped.splitlines() if 'the middleware lost' in line
                  and line.split(']: ')[-1].split(':')[0] in PACED_STREAMS]
    assert not lost_steps, lost_steps
    assert 0 < info['message_count'] == sum(counts.values()) == mcap_messages
    assert 'fc_impedance.write_error' in info['custom_data']
    for topic in ('/joint_states', '/wall/wrench', '/clock'):
        recorded = np.unique(_steps(data, topic))
        assert 0 < len(recorded) < steps + 1, topic  # a prefix: the disk filled up mid-run
        np.testing.assert_array_equal(recorded, np.arange(len(recorded)), err_msg=topic)  # contiguous from 0
    assert 'finished' in _log(tmp_path, 'simulator')  # the graph ran to its end without the recorder


def _read_only_dir(tmp_path):
    target = tmp_path / 'read_only'
    target.mkdir()
    if IS_ROOT:  # root ignores permission bits: a read-only mount is the real thing
        subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=64k,ro', 'tmpfs', str(target)], check=True)
        return target / 'bag', lambda: subprocess.run(['umount', str(target)], check=True)
    target.chmod(0o555)
    return target / 'bag', lambda: target.chmod(0o755)


def _file_in_the_way(tmp_path):
    (tmp_path / 'file').write_text('not a bag')
    return tmp_path / 'file', lambda: None


def _file_as_parent(tmp_path):
    (tmp_path / 'file').write_text('not a directory')
    return tmp_path / 'file' / 'bag', lambda: None


@pytest.mark.parametrize('make_output', [
    lambda tmp_path: (Path('/proc/fc_impedance_bag'), lambda: None),
    lambda tmp_path: (Path('/sys/fc_impedance_bag'), lambda: None),
    _read_only_dir, _file_in_the_way, _file_as_parent,
], ids=['proc', 'sys', 'read-only', 'file-in-the-way', 'file-as-parent'])
def test_an_unwritable_output_is_one_line_and_exit_2(tmp_path, make_output):
    output, cleanup = make_output(tmp_path)
    try:
        result = subprocess.run([str(BIN / 'recorder'), '--ros-args', '-p', f'output:={output}'],
                                capture_output=True, text=True, timeout=120)
        left = output.exists() and output.is_dir()
    finally:
        cleanup()
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    print(f'\n{output}: exit {result.returncode}: {lines}')
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith('recorder: ')
    assert not left


@pytest.mark.skipif(not IS_ROOT, reason='mounting a tmpfs needs root (RLIMIT_FSIZE on the whole process also stops '
                    "Fast DDS's shared-memory transport)")
def test_fc_bringup_record_on_a_full_disk_runs_to_its_end_and_exits_3(tmp_path):
    """In one process: the recorder's write error must not stop the composed graph."""
    duration_s = 3.0
    bag, preexec, how, cleanup = _full_disk(tmp_path, 384, 'tmpfs')  # zstd: ~230 KB a 1000 steps, full at ~1500
    try:
        result = subprocess.run([str(BIN / 'fc-bringup'), str(CONFIG), '--record', str(bag), '--duration',
                                 str(duration_s)], capture_output=True, text=True, timeout=RUN_TIMEOUT_S,
                                preexec_fn=preexec, start_new_session=True)
        data = read_bag(bag)
        counts = {topic: len(data[topic]) for topic in data}
    finally:
        cleanup()
    reason = [line for line in result.stderr.splitlines() if line.startswith('fc-bringup:')]
    print(f'\nfc-bringup --record, {how}: exit {result.returncode}; recorded {counts}; summary: '
          f'{result.stdout.splitlines()[:1]}; reason: {reason}')
    assert result.returncode == 3, result.stderr
    assert len(reason) == 1 and 'recording stopped early' in reason[0] and 'Traceback' not in result.stderr
    assert '3000 steps' in result.stdout + result.stderr  # the simulator finished the whole run
    for topic in ('/joint_states', '/clock'):
        recorded = np.unique(_steps(data, topic))
        assert 0 < len(recorded) < duration_s * 1000
        np.testing.assert_array_equal(recorded, np.arange(len(recorded)), err_msg=topic)
