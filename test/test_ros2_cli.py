"""The colcon-built package driven through the real upstream `ros2` command: `ros2 run` of each executable, `ros2
param get/set` with good and bad values, `ros2 topic echo/hz`, `ros2 service call` of the simulator's ~/reset, and
`ros2 launch fc_impedance fc_impedance.launch.py` with its arguments.

The `ros2` CLI and launch come from ../shared/ros2-wheels (installed by `make venv` when that folder exists); the
tests skip, with the reason, where they are missing. Environment as that folder's README says: AMENT_PREFIX_PATH the
venv prefix, then install/setup.bash of the colcon workspace; graph verbs with --no-daemon --spin-time 3 (discovery
takes 0-2.7 s here); every `ros2 run` / `ros2 launch` in its own process group, stopped with SIGINT to the group.
`ros2 param set` exits 0 even when the node refuses a value: its text is checked and the value read back.
"""

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from conftest import DEADLINE_S

pytestmark = [pytest.mark.ros, pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
ROS2 = VENV_BIN / 'ros2'
COLCON = VENV_BIN / 'colcon'
GRAPH = ['--no-daemon', '--spin-time', '3']
#: For the verbs that name their node (param get/set): they poll the graph until the node is there (``--timeout``),
#: so the fixed discovery spin of a listing verb would only add its 3 s to every call.
LOOKUP = ['--no-daemon', '--spin-time', '0.2', '--timeout', '30']
BAD_OUTPUT = re.compile(r'Traceback|\[ERROR\]|\[FATAL\]')

if not ROS2.exists():
    pytest.skip('the ros2 CLI is not installed in this venv (make venv installs it from ../shared/ros2-wheels when '
                'that folder exists)', allow_module_level=True)
if not COLCON.exists():
    pytest.skip('colcon is not installed (make venv installs it from requirements.txt)', allow_module_level=True)


@pytest.fixture(scope='module')
def workspace(colcon_build):
    """The package built with colcon (conftest), and the environment of its install/setup.bash (over
    AMENT_PREFIX_PATH=venv)."""
    root, environment = colcon_build
    sourced = subprocess.run(['bash', '-c', 'source install/setup.bash && env -0'], cwd=root, env=environment,
                             capture_output=True, text=True, timeout=60, check=True)
    environment = dict(entry.split('=', 1) for entry in sourced.stdout.split('\0') if '=' in entry)
    assert environment['AMENT_PREFIX_PATH'].split(os.pathsep)[:2] == [str(root / 'install' / 'fc_impedance'),
                                                                      str(VENV_BIN.parent)]
    yield root, environment
    # Nothing here uses the daemon (--no-daemon; hz and service call have their own node); stop one if it started.
    subprocess.run([str(ROS2), 'daemon', 'stop'], env=environment, capture_output=True, timeout=60)


#: Runs ``ros2 ARGS`` with SIGINT at its default, as a terminal's foreground command has it. A suite started as a
#: background job of a script (``make test &``, ``nohup``) inherits SIGINT ignored, and ros2 launch, which counts
#: on Python's own SIGINT handler (Python installs none over an inherited SIG_IGN), would never see the signal.
DEFAULT_SIGINT = ('import os, signal, sys; signal.signal(signal.SIGINT, signal.SIG_DFL); '
                  'os.execv(sys.argv[1], sys.argv[1:])')

class Commands:
    """`ros2 ...` commands in the workspace's environment; long-running ones in their own process groups."""

    def __init__(self, root, environment, tmp_path):
        self.root, self.environment, self.tmp_path = root, environment, tmp_path
        self.background = []

    def run(self, *arguments, timeout=DEADLINE_S) -> subprocess.CompletedProcess:
        return subprocess.run([str(ROS2), *arguments], cwd=self.tmp_path, env=self.environment,
                              capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)

    def start(self, label, *arguments) -> subprocess.Popen:
        log = open(self.tmp_path / f'{label}.log', 'w')  # noqa: SIM115 (closed in stop)
        process = subprocess.Popen([sys.executable, '-c', DEFAULT_SIGINT, str(ROS2), *arguments], cwd=self.tmp_path,
                                   env=self.environment, stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, start_new_session=True)
        process.label, process.log = label, log
        self.background.append(process)
        return process

    def log(self, process) -> str:
        process.log.flush()
        return (self.tmp_path / f'{process.label}.log').read_text()

    def interrupt(self, process, timeout=DEADLINE_S, group=True) -> int:
        """SIGINT to the process group (ros2 run does not forward signals), or with ``group=False`` to the process
        alone (ros2 launch forwards it to each node); the group is empty afterwards."""
        if process.poll() is None:
            (os.killpg if group else os.kill)(process.pid, signal.SIGINT)
        return self._reap(process, timeout)

    def interrupt_all(self, processes, timeout=DEADLINE_S) -> dict:
        """SIGINT to every process group at once, as one Ctrl-C reaches every node a terminal started; the exit
        code of each by label."""
        for process in processes:
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        return {process.label: self._reap(process, timeout) for process in processes}

    @staticmethod
    def _reap(process, timeout) -> int:
        code = process.wait(timeout=timeout)
        deadline = time.monotonic() + timeout
        while _group_alive(process.pid) and time.monotonic() < deadline:
            time.sleep(0.05)  # the group's last members are being reaped; bounded by the deadline
        assert not _group_alive(process.pid), f'{process.label}: processes left in its group'
        return code

    def close(self):
        for process in self.background:
            if _group_alive(process.pid):
                os.killpg(process.pid, signal.SIGKILL)
            if process.poll() is None:
                process.wait()
            process.log.close()

    def wait_for_nodes(self, names, timeout=DEADLINE_S) -> set:
        """`ros2 node list` until every name is listed (discovery is uneven here); returns what was listed last."""
        return self._wait_listed('node', names, timeout)

    def wait_for_services(self, names, timeout=DEADLINE_S) -> set:
        """`ros2 service list` until every name is listed: one CLI run's spin can end before a loaded machine's
        discovery has brought every service (seen once in five fresh-clone runs); returns what was listed last."""
        return self._wait_listed('service', names, timeout)

    def _wait_listed(self, verb, names, timeout) -> set:
        deadline, listed = time.monotonic() + timeout, set()
        while time.monotonic() < deadline:
            listed = set(self.run(verb, 'list', *GRAPH).stdout.split())
            if set(names) <= listed:
                break
        return listed

    def param_get(self, node, name) -> str:
        result = self.run('param', 'get', *LOOKUP, node, name)
        assert result.returncode == 0, result.stdout + result.stderr
        return result.stdout.strip()

    def param_set(self, node, name, value) -> subprocess.CompletedProcess:
        result = self.run('param', 'set', *LOOKUP, node, name, value)
        assert result.returncode == 0, result.stdout + result.stderr  # 0 even when refused: callers read the text
        return result


def _group_alive(pgid) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture
def ros2(workspace, tmp_path):
    commands = Commands(*workspace, tmp_path)
    yield commands
    commands.close()


def _long_scenario(workspace, tmp_path, duration_s=600.0) -> Path:
    """The installed case1_force_cancel.yaml with a duration no test reaches: the graph runs until stopped."""
    root, _ = workspace
    installed = root / 'install' / 'fc_impedance' / 'share' / 'fc_impedance' / 'config' / 'case1_force_cancel.yaml'
    document = yaml.safe_load(installed.read_text())
    document['simulator']['ros__parameters']['duration_s'] = duration_s
    path = tmp_path / 'long.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


#: Open, not this test's subject: on a loaded machine (load average 6-8, seven node processes and the CLI on 2 cores)
#: the recorder reports (ERROR) messages the middleware lost, mid-run (up to 151 on /effort_controller/commands)
#: and while the graph is stopped; these tests check that the bag is closed, not that it is complete.
RECORDER_LOSS = re.compile(r'\[recorder\]: \S+: the middleware lost \d+ messages')


def _quiet(text) -> list:
    return [line for line in text.splitlines() if BAD_OUTPUT.search(line) and not RECORDER_LOSS.search(line)]


def test_ros2_run_param_topic_and_service_verbs_on_the_colcon_built_package(workspace, ros2, tmp_path):
    config = str(_long_scenario(workspace, tmp_path))
    run_arguments = ['--ros-args', '--params-file', config]
    executables = {
        'simulator': [], 'trajectory': [], 'impedance_controller': [],
        'recorder': ['-p', f'recorder:output:={tmp_path / "bag"}', '-p', 'recorder:topics:=[/simulator/status]'],
        'visualizer': [], 'description': [],
        'fault_injector': ['-p', 'fault_injector:output_topic:=/joint_states_disturbed'],
    }
    processes = {name: ros2.start(name, 'run', 'fc_impedance', name, *run_arguments, *extra)
                 for name, extra in executables.items()}
    # Paused while the graph verbs run: the lockstep loop would take both cores from the CLI (slow, not wrong).
    pause = ros2.run('service', 'call', '/simulator/pause', 'std_srvs/srv/SetBool', '{data: true}')
    assert pause.returncode == 0 and 'success=True' in pause.stdout, pause
    listed = ros2.wait_for_nodes([f'/{name}' for name in executables])
    assert {f'/{name}' for name in executables} <= listed, (listed, {n: ros2.log(p) for n, p in processes.items()})

    # param get / set: a good value is taken, a bad one refused with the reason and nothing changed.
    controller = '/impedance_controller'
    assert ros2.param_get(controller, 'mode') == 'String value is: force_cancel'
    assert 'Set parameter successful' in ros2.param_set(controller, 'mode', 'hogan').stdout
    assert ros2.param_get(controller, 'mode') == 'String value is: hogan'
    refused = ros2.param_set(controller, 'mode', 'telepathy')
    assert 'Setting parameter failed' in refused.stderr and 'telepathy' in refused.stderr, refused
    assert ros2.param_get(controller, 'mode') == 'String value is: hogan'
    refused = ros2.param_set(controller, 'impedance.stiffness', '[-1.0, 2000.0]')
    assert 'Setting parameter failed' in refused.stderr, refused
    assert ros2.param_get(controller, 'impedance.stiffness') == 'Double values are: [3000.0, 3000.0]'
    assert '/simulator/reset' in ros2.wait_for_services(['/simulator/reset'])

    # topic echo / hz: the simulator's state is on /joint_states, by name.
    resume = ros2.run('service', 'call', '/simulator/pause', 'std_srvs/srv/SetBool', '{data: false}')
    assert resume.returncode == 0 and 'success=True' in resume.stdout, resume
    echo = ros2.run('topic', 'echo', '--no-daemon', '--once', '/joint_states', 'sensor_msgs/msg/JointState')
    assert echo.returncode == 0 and re.search(r'name:\n- joint1\n- joint2', echo.stdout), echo
    hz = ros2.start('hz', 'topic', 'hz', '--window', '50', '/joint_states')
    deadline = time.monotonic() + DEADLINE_S
    while 'average rate' not in ros2.log(hz) and time.monotonic() < deadline and hz.poll() is None:
        time.sleep(0.1)  # hz prints once a second once it has a window of messages; bounded by the deadline
    rates = [float(rate) for rate in re.findall(r'average rate: ([0-9.]+)', ros2.log(hz))]
    ros2.interrupt(hz)
    assert rates and all(rate > 0.0 for rate in rates), ros2.log(hz)

    # service call ~/reset: the simulator goes back to t = 0 and the loop resumes.
    reset = ros2.run('service', 'call', '/simulator/reset', 'std_srvs/srv/Trigger')
    assert reset.returncode == 0 and 'success=True' in reset.stdout, reset
    deadline = time.monotonic() + DEADLINE_S
    while 'reset: back to t = 0' not in ros2.log(processes['simulator']) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert 'reset: back to t = 0' in ros2.log(processes['simulator'])

    # SIGINT to each process group: every node exits 0, quietly.
    codes = ros2.interrupt_all(processes.values())
    assert codes == dict.fromkeys(executables, 0), {n: ros2.log(p) for n, p in processes.items()}
    noisy = {name: _quiet(ros2.log(process)) for name, process in processes.items() if _quiet(ros2.log(process))}
    assert not noisy, noisy
    assert (tmp_path / 'bag' / 'metadata.yaml').is_file()


def test_a_parameter_file_with_an_unknown_key_or_bad_syntax_under_ros2_run(workspace, ros2, tmp_path):
    typo = tmp_path / 'typo.yaml'
    typo.write_text('trajectory:\n  ros__parameters:\n    radiuss: 0.3\n    kind: circle\n')
    trajectory = ros2.start('typo', 'run', 'fc_impedance', 'trajectory', '--ros-args', '--params-file', str(typo))
    deadline = time.monotonic() + DEADLINE_S
    while 'unknown parameter' not in ros2.log(trajectory) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert re.search(r"\[WARN\].*unknown parameter\(s\).*: radiuss$", ros2.log(trajectory), re.MULTILINE), \
        ros2.log(trajectory)
    assert ros2.interrupt(trajectory) == 0
    broken = tmp_path / 'broken.yaml'
    broken.write_text('trajectory:\n  ros__parameters:\n    center: [0.8, 1.0\n')
    for path in (broken, tmp_path / 'missing.yaml'):
        result = ros2.run('run', 'fc_impedance', 'trajectory', '--ros-args', '--params-file', str(path))
        lines = [line for line in (result.stdout + result.stderr).splitlines()
                 if line.strip() and not line.startswith('[ros2run]')]  # ros2 run's own 'exited with failure 2'
        assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith('trajectory: '), result
        assert str(path) in lines[0]


def test_ros2_launch_starts_the_graph_with_its_arguments_and_sigint_stops_every_node(workspace, ros2, tmp_path):
    config = _long_scenario(workspace, tmp_path)
    bag = tmp_path / 'launch_bag'
    launch = ros2.start('launch', 'launch', 'fc_impedance', 'fc_impedance.launch.py', f'config:={config}',
                        'mode:=adaptive', 'timing:=lockstep', f'record:={bag}', 'visualize:=true')
    names = ['/simulator', '/trajectory', '/impedance_controller', '/recorder', '/visualizer', '/description']
    listed = ros2.wait_for_nodes(names)
    assert set(names) <= listed, (listed, ros2.log(launch))
    assert ros2.param_get('/impedance_controller', 'mode') == 'String value is: adaptive'
    assert ros2.param_get('/simulator', 'timing') == 'String value is: lockstep'
    assert ros2.param_get('/recorder', 'output') == f'String value is: {bag}'
    # To launch alone, which signals each node: a SIGINT to the whole group reaches a node and launch at once, and
    # launch's own SIGINT to a node that has just exited reaps it in Popen.send_signal (CPython 3.11), so that the
    # asyncio child watcher reports a clean exit as "exit code 255" (seen once in a parallel make test).
    assert ros2.interrupt(launch, group=False) == 0, ros2.log(launch)
    log = ros2.log(launch)
    assert log.count('process started with pid') == len(names), log
    assert log.count('process has finished cleanly') == len(names), log
    assert not _quiet(log), _quiet(log)
    assert (bag / 'metadata.yaml').is_file()


def test_ros2_launch_with_the_default_scenario_ends_with_the_simulator(ros2):
    """No arguments: the installed case1_force_cancel.yaml (10 s); the launch ends when the simulator finishes."""
    launch = ros2.start('default', 'launch', 'fc_impedance', 'fc_impedance.launch.py')
    assert launch.wait(timeout=300) == 0, ros2.log(launch)
    log = ros2.log(launch)
    assert 'finished at t = 10 s after 10000 steps' in log and 'mode force_cancel' in log, log
    assert log.count('process has finished cleanly') == 3 and not _quiet(log), log


def test_ros2_launch_respawns_a_killed_controller_and_the_run_finishes(workspace, ros2, tmp_path):
    """respawn:=true: kill -9 of the controller mid-run; launch starts it again at once, the lockstep simulator
    re-sends the pending step until the new process answers (its default lockstep_timeout_s covers the restart) and
    the launch ends with the simulator, exit 0."""
    config = _long_scenario(workspace, tmp_path, duration_s=3.0)
    launch = ros2.start('respawn', 'launch', 'fc_impedance', 'fc_impedance.launch.py', f'config:={config}',
                        'respawn:=true')
    started = re.compile(r'\[(impedance_controller-\d+)\]: process started with pid \[(\d+)\]')
    deadline = time.monotonic() + DEADLINE_S
    while 'first command after' not in ros2.log(launch) and time.monotonic() < deadline:
        time.sleep(0.05)  # polling the log for the run's start; the deadline bounds it
    log = ros2.log(launch)
    assert 'first command after' in log, log
    label, pid = started.search(log).groups()
    os.kill(int(pid), signal.SIGKILL)
    assert launch.wait(timeout=300) == 0, ros2.log(launch)
    log = ros2.log(launch)
    assert len(started.findall(log)) == 2 and f'[{label}]: process has died [pid {pid}, exit code -9' in log, log
    assert 'answered after' in log and 'finished at t = 3 s after 3000 steps' in log, log
    assert [line for line in _quiet(log) if 'process has died' not in line] == [], _quiet(log)


@pytest.mark.parametrize('arguments, reason', [
    (['mode:=telepathy'], "Valid options are: ['', 'hogan', 'force_cancel', 'adaptive']"),
    (['config:=/nonexistent/scenario.yaml'], 'cannot read parameter file /nonexistent/scenario.yaml'),
    (['respawn_delay:=-1'], "launch argument respawn_delay must be a number of seconds >= 0, got '-1'"),
    (['respawn:=maybe'], "Valid options are: ['true', 'false']"),
])
def test_ros2_launch_refuses_a_bad_argument_before_any_node_starts(ros2, arguments, reason):
    result = ros2.run('launch', 'fc_impedance', 'fc_impedance.launch.py', *arguments)
    assert result.returncode != 0 and reason in result.stdout + result.stderr, result
    assert 'process started' not in result.stdout + result.stderr
    assert 'Traceback' not in result.stdout + result.stderr
