"""Session-wide ROS isolation and the fixtures of the ROS tests.

DDS stays on loopback (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, always) and on a domain of this session (a random
ROS_DOMAIN_ID unless one is set, e.g. by `make test`), so concurrent sessions on the host never see each other's
nodes. Both are set at import, before any test initialises rclpy, and are inherited by the subprocesses; each
pytest-xdist worker (``make test`` runs two) shifts the domain by its index.

Each ROS test gets a private rclpy Context (``ros_context``: ``rclpy.init(context=ctx)`` ... ``ctx.try_shutdown()``)
and an executor on it; ``ros_nodes`` destroys the nodes it made in a fixed order (executor first, then nodes, then
the context). Waiting is always on a condition with a deadline (``spin_until``), never a fixed sleep.
"""

import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest


def worker_domain(domain: int, worker: str | None) -> int:
    """The ROS_DOMAIN_ID of one pytest-xdist worker (``gw0``, ``gw1``, ...): the session's domain shifted by the
    worker's index within 1..101, so parallel workers, whose tests use the same node and topic names, never meet."""
    if not worker or not worker.startswith('gw'):
        return domain
    return (domain - 1 + int(worker[2:])) % 101 + 1


os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
if not os.environ.get('ROS_DOMAIN_ID', '').strip():
    os.environ['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 101))  # valid with the default port map
os.environ['ROS_DOMAIN_ID'] = str(worker_domain(int(os.environ['ROS_DOMAIN_ID']),
                                                os.environ.get('PYTEST_XDIST_WORKER')))

CONFIG = Path(__file__).resolve().parents[1] / 'config'

#: Session fixtures that tests share: the tests using one run in one pytest-xdist worker (``--dist loadgroup``), so
#: it is made once.
SHARED_FIXTURE_GROUPS = {'paper_runs': 'paper_runs', 'colcon_build': 'colcon_build'}
#: Modules whose tests run in one worker: Ray's local clusters, one at a time.
SERIAL_MODULES = {'test_sweep.py': 'ray'}


def pytest_collection_modifyitems(config, items):
    for item in items:
        groups = [group for fixture, group in SHARED_FIXTURE_GROUPS.items()
                  if fixture in getattr(item, 'fixturenames', ())]
        groups += [SERIAL_MODULES[item.path.name]] if item.path.name in SERIAL_MODULES else []
        if groups:
            item.add_marker(pytest.mark.xdist_group(groups[0]))


#: Generous deadline for conditions that depend on discovery or on a loaded machine (s).
DEADLINE_S = 60.0


def spin_until(executor, condition, timeout_sec: float = DEADLINE_S) -> bool:
    """spin_once until ``condition()`` or the deadline; returns ``condition()``."""
    deadline = time.monotonic() + timeout_sec
    while not condition():
        left = deadline - time.monotonic()
        if left <= 0.0:
            return bool(condition())
        executor.spin_once(timeout_sec=min(0.05, left))
    return True


def wait_future(executor, future, timeout_sec: float = DEADLINE_S):
    """The result of an rclpy Future, spinning ``executor``; fails the test on timeout."""
    assert spin_until(executor, future.done, timeout_sec), f'no answer within {timeout_sec} s'
    return future.result()


@pytest.fixture
def ros_context():
    import rclpy

    context = rclpy.Context()
    rclpy.init(args=[], context=context)
    yield context
    context.try_shutdown()


class NodeSet:
    """Nodes of one test on one executor; ``close`` removes and destroys them (then the executor)."""

    def __init__(self, context, executor_kind='events'):
        from fc_impedance.nodes import make_executor

        self.context = context
        self.executor = make_executor(executor_kind, context)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin_until(self, condition, timeout_sec: float = DEADLINE_S) -> bool:
        return spin_until(self.executor, condition, timeout_sec)

    def wait(self, future, timeout_sec: float = DEADLINE_S):
        return wait_future(self.executor, future, timeout_sec)

    def close(self):
        for node in self.nodes:
            self.executor.remove_node(node)
        self.executor.shutdown()
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes = []


@pytest.fixture
def ros_nodes(ros_context):
    nodes = NodeSet(ros_context)
    yield nodes
    nodes.close()


#: The paper's three scenarios, run full length through the graph by test_ros_graph.py and test_report_from_bags.py.
PAPER_SCENARIOS = ('case1_hogan', 'case1_force_cancel', 'case2_adaptive')


@pytest.fixture(scope='session')
def paper_runs(tmp_path_factory):
    """Each of the paper's scenarios once, full length, lockstep, in this process, with the recorder node in the
    graph as ``fc-bringup --record`` runs it: {'series': {name: what the graph's topics carried}, 'bags': the
    directory of the bags (one per name, the scenario file beside each)}. Shared: one run serves the graph-vs-offline
    checks and the report from the bags."""
    from fc_impedance.tools.bringup import Graph, recorder_factory, save_scenario_beside_bag

    bags = tmp_path_factory.mktemp('paper_runs') / 'bags'
    bags.mkdir()
    series = {}
    for name in PAPER_SCENARIOS:
        config, bag = CONFIG / f'{name}.yaml', bags / name
        with Graph(config, timing='lockstep', extra_node_factories=[recorder_factory(bag)]) as graph:
            graph.run(timeout_sec=300)
            series[name] = graph.time_series()
            assert not [r.write_error for r in graph.recorders() if getattr(r, 'write_error', '')]
        save_scenario_beside_bag(config, bag)
    return {'series': series, 'bags': bags}


#: What a copy of the checkout for a colcon build leaves out (environments, builds, outputs, caches).
COPY_IGNORE = ('.venv', '.git', 'build', 'install', 'log', 'runs', 'bags', '__pycache__', '*.egg-info', '.pytest_cache',
               '.ruff_cache')


@pytest.fixture(scope='session')
def colcon_build(tmp_path_factory):
    """This checkout copied to src/fc_impedance of a new workspace and built there with ``colcon build`` once for the
    session (test_colcon.py checks the install, test_ros2_cli.py runs it): (workspace root, the environment of the
    build: the venv first on PATH and as AMENT_PREFIX_PATH, no PYTHONPATH). Skipped where colcon is missing."""
    venv_bin = Path(sys.executable).parent
    colcon = shutil.which('colcon', path=str(venv_bin)) or shutil.which('colcon')
    if colcon is None:
        pytest.skip('colcon is not installed (make venv installs it from requirements.txt)')
    root = tmp_path_factory.mktemp('ws')
    shutil.copytree(CONFIG.parent, root / 'src' / 'fc_impedance', ignore=shutil.ignore_patterns(*COPY_IGNORE))
    environment = dict(os.environ, PATH=f"{venv_bin}{os.pathsep}{os.environ.get('PATH', '')}",
                       AMENT_PREFIX_PATH=str(venv_bin.parent), PYTHONUNBUFFERED='1')
    environment.pop('PYTHONPATH', None)
    built = subprocess.run([colcon, 'build', '--packages-select', 'fc_impedance'], cwd=root, env=environment,
                           capture_output=True, text=True, timeout=600)
    assert built.returncode == 0, built.stdout + built.stderr
    return root, environment
