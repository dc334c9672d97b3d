"""The layers of docs/architecture.md, read from the imports: each layer imports only from itself and below, no
module imports itself back through others, and the cores run without ROS."""

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Layer of each package, lowest first (docs/architecture.md).
LAYERS = (
    ('core', ('fc_impedance', 'fc_impedance.core')),
    ('plant', ('fc_sim', 'fc_sim.core')),
    ('analysis', ('fc_impedance.analysis', 'fc_impedance.bags')),
    ('nodes', ('fc_impedance.nodes', 'fc_sim.nodes')),
    ('tools', ('fc_impedance.tools',)),
)
#: What a core must not import: the ROS client library and the message packages.
ROS_PACKAGES = ('rclpy', 'rosidl_runtime_py', 'rosidl_parser', 'rcl_interfaces', 'builtin_interfaces', 'std_msgs',
                'std_srvs', 'sensor_msgs', 'geometry_msgs', 'trajectory_msgs', 'rosgraph_msgs', 'diagnostic_msgs',
                'visualization_msgs', 'launch', 'launch_ros')


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix('').parts)
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


def modules() -> dict:
    """{module: set of modules it imports} for every module of the two packages, imports inside functions too."""
    graph = {}
    for package in ('fc_impedance', 'fc_sim'):
        for path in sorted((ROOT / package).rglob('*.py')):
            name = module_name(path)
            imported = set()
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    imported.update(alias.name for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    imported.add(node.module)
            graph[name] = imported
    return graph


def layer_of(module: str) -> int:
    best = None
    for index, (_, packages) in enumerate(LAYERS):
        for package in packages:
            if (module == package or module.startswith(package + '.')) and (best is None or len(package) > best[1]):
                best = (index, len(package))
    assert best is not None, f'{module} belongs to no layer of docs/architecture.md'
    return best[0]


def project_imports(graph: dict, module: str) -> set:
    """The project's modules ``module`` imports (an imported name resolved to the longest module it names)."""
    found = set()
    for name in graph[module]:
        while name and name not in graph:
            name = name.rpartition('.')[0]
        if name and name != module:
            found.add(name)
    return found


def test_every_module_imports_only_its_own_layer_and_those_below():
    graph = modules()
    wrong = [f'{module} ({LAYERS[layer_of(module)][0]}) imports {target} ({LAYERS[layer_of(target)][0]})'
             for module in graph for target in project_imports(graph, module) if layer_of(target) > layer_of(module)]
    assert not wrong, '\n'.join(wrong)


def test_no_import_cycles_between_modules():
    graph = modules()
    edges = {module: project_imports(graph, module) for module in graph}
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(module):  # Tarjan's strongly connected components
        index[module] = low[module] = len(index)
        stack.append(module)
        on_stack.add(module)
        for target in edges[module]:
            if target not in index:
                visit(target)
                low[module] = min(low[module], low[target])
            elif target in on_stack:
                low[module] = min(low[module], index[target])
        if low[module] == index[module]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == module:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    sys.setrecursionlimit(10000)
    for module in sorted(edges):
        if module not in index:
            visit(module)
    assert not cycles, cycles


def test_the_cores_import_no_ros():
    graph = modules()
    wrong = [f'{module} imports {name}' for module, names in graph.items() if layer_of(module) <= 2
             for name in names if name.split('.')[0] in ROS_PACKAGES]
    assert not wrong, '\n'.join(wrong)


def test_the_controller_and_the_step_protocol_run_without_rclpy():
    """Importing and driving the controller core and the simulator's protocol loads no ROS module at all."""
    script = f'''
import sys
sys.path.insert(0, {str(ROOT)!r})
from fc_impedance.core.controller import ImpedanceController
from fc_sim.core.lockstep import StepProtocol
from fc_sim.core.scenario import load_scenario
from fc_sim.core.runner import run_scenario
scenario = load_scenario({str(ROOT / 'config' / 'case1_hogan.yaml')!r})
scenario.simulator['duration_s'] = 0.01
series = run_scenario(scenario)
protocol = StepProtocol(scenario.simulator, 0.0)
assert protocol.supervise(0.0, 1, 1, lambda: True) == 'publish'
loaded = sorted(name for name in sys.modules if name.split('.')[0] in {ROS_PACKAGES!r})
assert not loaded, loaded
print(len(series.t))
'''
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '10'


def test_no_node_module_imports_scipy_until_a_law_factors_a_matrix():
    """scipy.linalg is a third of a node's start-up: the node modules load none of it, and the stand-in the laws
    call gives scipy's own functions once they are used."""
    from fc_impedance.executables import NODE_MODULES
    script = f'''
import importlib, sys
sys.path.insert(0, {str(ROOT)!r})
for module in {sorted(NODE_MODULES.values())!r}:
    importlib.import_module(module)
print(sorted(name for name in sys.modules if name.split('.')[0] == 'scipy'))
from fc_impedance.core.scipy_linalg import lapack, solve_continuous_lyapunov
import numpy as np
import scipy.linalg
assert lapack.dpotrf is scipy.linalg.lapack.dpotrf and 'dpotrf' in vars(lapack)  # kept: later reads are plain
a, q = np.array([[-1.0, 2.0], [0.0, -3.0]]), -np.eye(2)
x = solve_continuous_lyapunov(a, q)
assert np.allclose(a @ x + x @ a.T, q), x
'''
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == '[]', result.stdout
