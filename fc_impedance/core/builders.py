"""The core's objects from a node's parameters (the tables of ``fc_impedance.core.parameters``), built once here for
the nodes, the offline runner and the tools alike.

A node's model of the arm is the URDF one (``robot_description`` or ``robot_description_file`` set) or, when neither is
set, the paper's closed-form planar arm from its ``<prefix>.*`` parameters (the controller's ``model.*``, the
simulator's ``arm.*``). Everything downstream takes the model, not its kind; ``law_from_parameters`` gives the
closed-form arm its own laws (the same interface, the paper's numbers on plain floats).
"""

import math

import numpy as np

from fc_impedance.core.adaptation import GateSettings
from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import (
    AdaptiveLaw,
    AdaptiveRobustness,
    ForceCancelLaw,
    FourierBasis,
    HoganLaw,
    SingularityDamping,
    check_mode,
)
from fc_impedance.core.parameters import PAPER_LYAPUNOV_Q
from fc_impedance.core.reference import make_reference
from fc_impedance.core.safety import EffortLimiter
from fc_impedance.core.task_space import TASK_ROWS, TaskSpace

#: The description parameters a node without a URDF of its own may take from another's (the simulator from the
#: controller).
DESCRIPTION_PARAMETERS = ('robot_description', 'robot_description_file', 'base_frame', 'tool_frame', 'locked_joints')


def uses_urdf(params: dict) -> bool:
    """True when a node's parameters name a URDF (else: the paper's closed-form two-link arm)."""
    return bool(params['robot_description'].strip() or params['robot_description_file'].strip())


def arm_from_parameters(params: dict, prefix: str) -> TwoLinkArm:
    """The closed-form arm from ``<prefix>.link_masses`` ... ``<prefix>.gravity`` and ``joint_names``."""
    return TwoLinkArm(ArmParameters(
        link_masses=tuple(params[f'{prefix}.link_masses']),
        link_lengths=tuple(params[f'{prefix}.link_lengths']),
        com_distances=tuple(params[f'{prefix}.com_distances']),
        link_inertias=tuple(params[f'{prefix}.link_inertias']),
        gravity=params[f'{prefix}.gravity']), params['joint_names'])


def locked_positions_from_parameters(params: dict) -> dict:
    """{name: position} from the 'name:position' entries of locked_joints ('*' = every other movable joint)."""
    positions = {}
    for entry in params['locked_joints']:
        name, separator, value = str(entry).rpartition(':')
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not separator or not name or not math.isfinite(number):
            raise ConfigurationError(f"locked_joints entries are 'name:position' with a finite position, got "
                                     f'{entry!r}')
        positions[name] = number
    return positions


def robot_from_parameters(params: dict, relative_to=None, gravity: float | None = None):
    """RobotModel of a node's URDF parameters (controller: ``model.gravity``, simulator: ``arm.gravity``)."""
    from fc_impedance.core.robot import RobotModel, read_description  # Pinocchio only where a URDF is used
    text, source = read_description(params['robot_description'], params['robot_description_file'], relative_to)
    positions = locked_positions_from_parameters(params)
    joints = params['joint_names']
    default = positions.pop('*', None)
    robot = RobotModel(text, joints, params['base_frame'], params['tool_frame'], positions, source=source,
                       gravity=9.81 if gravity is None else gravity)
    if default is not None and default != 0.0:
        others = {name: default for name in robot.locked_positions if name not in positions}
        robot = RobotModel(text, joints, params['base_frame'], params['tool_frame'], {**positions, **others},
                           source=source, gravity=robot.gravity)
    return robot


def model_from_parameters(params: dict, prefix: str = 'model', relative_to=None):
    """The node's model of the arm: its URDF's (RobotModel) or the paper's closed-form arm (TwoLinkArm)."""
    if uses_urdf(params):
        return robot_from_parameters(params, relative_to, params[f'{prefix}.gravity'])
    if params.get('task', 'planar_xy') != 'planar_xy':
        raise ConfigurationError(f"the paper's closed-form arm moves in its plane: task planar_xy, got "
                                 f"{params['task']!r}; give a robot_description_file for another task")
    return arm_from_parameters(params, prefix)


def impedance_from_parameters(params: dict, dimension: int | None = None) -> TargetImpedance:
    """M, B, K from their diagonals; ``dimension`` (default: the task's) is the number of values each needs."""
    dimension = len(TASK_ROWS[params['task']]) if dimension is None else dimension
    names = ('impedance.inertia', 'impedance.damping', 'impedance.stiffness')
    for name in names:
        if len(params[name]) != dimension:
            raise ConfigurationError(f"parameter {name} is the diagonal for the {dimension} coordinates of task "
                                     f"{params['task']}: give {dimension} values, got {params[name]!r}")
    return TargetImpedance(*(np.asarray(params[name], dtype=float) for name in names))


def lyapunov_q_from_parameters(params: dict, dimension: int) -> np.ndarray:
    """(2k)×(2k) Q from the full row-major matrix or from 3 values per axis (position, cross, rate weights)."""
    values = np.asarray(params['adaptive.lyapunov_q'], dtype=float)
    size = 2 * dimension
    if dimension != 2 and values.tolist() == PAPER_LYAPUNOV_Q:
        # The default (the paper's 4x4) on another task: the paper's x-axis weights on every axis.
        values = np.tile([PAPER_LYAPUNOV_Q[0], PAPER_LYAPUNOV_Q[2], PAPER_LYAPUNOV_Q[10]], dimension)
    if values.size == size * size:
        return values.reshape(size, size)
    if values.size == 3 * dimension:
        q_matrix = np.zeros((size, size))
        for axis, (position, cross, rate) in enumerate(values.reshape(dimension, 3)):
            q_matrix[axis, axis], q_matrix[dimension + axis, dimension + axis] = position, rate
            q_matrix[axis, dimension + axis] = q_matrix[dimension + axis, axis] = cross
        return q_matrix
    raise ConfigurationError(f'parameter adaptive.lyapunov_q needs {size * size} values ({size}x{size} row-major) or '
                             f'{3 * dimension} (3 per task axis) for task {params["task"]}, got {values.size}')


def initial_weights_from_parameters(params: dict, axes) -> np.ndarray:
    """Ŵ(0): the leading entries of each task axis's column from ``adaptive.initial_weights_<axis>``, zeros after."""
    terms = params['adaptive.basis_terms']
    weights = np.zeros((terms, len(axes)))
    for column, axis in enumerate(axes):
        leading = params[f'adaptive.initial_weights_{axis}']
        if len(leading) > terms:
            raise ConfigurationError(f'parameter adaptive.initial_weights_{axis} has {len(leading)} entries but the '
                                     f'basis has only {terms}')
        weights[:len(leading), column] = leading
    return weights


def law_from_parameters(params: dict, model, mode: str | None = None):
    """The law named by ``mode`` (default: the ``mode`` parameter) for ``model``: the closed-form laws for the paper's
    arm, the task-space laws (``fc_impedance.core.task_laws``) for any other; the same interface."""
    mode = check_mode(params['mode'] if mode is None else mode)
    task = TaskSpace(params['task'])
    impedance = impedance_from_parameters(params, task.dimension)
    singularity = SingularityDamping(params['singularity.threshold'], params['singularity.max_damping'])
    if mode == 'adaptive':
        basis = FourierBasis(params['adaptive.basis_terms'], params['adaptive.basis_period_s'],
                             params['adaptive.basis_constant'])
        robustness = AdaptiveRobustness(params['adaptive.robustness'], params['adaptive.weight_bound'],
                                        params['adaptive.sigma'])
        adaptive = (basis, params['adaptive.gamma'], lyapunov_q_from_parameters(params, task.dimension),
                    initial_weights_from_parameters(params, task.axes), robustness)
        gate = gate_from_parameters(params, basis)
    if isinstance(model, TwoLinkArm):
        if params['force_cancel.coupling'] != 'full':
            raise ConfigurationError(f"force_cancel.coupling {params['force_cancel.coupling']} separates the "
                                     'translation and rotation rows of the task-space inertia; the 2-link arm has '
                                     'no rotation rows: use coupling full')
        if mode == 'hogan':
            return HoganLaw(model, impedance, singularity, task)
        if mode == 'force_cancel':
            return ForceCancelLaw(model, impedance, singularity, task)
        return AdaptiveLaw(model, impedance, *adaptive, singularity=singularity, task=task, gate=gate,
                           feedforward=params['adaptive.feedforward'])
    from fc_impedance.core.task_laws import PostureImpedance, TaskAdaptiveLaw, TaskForceCancelLaw, TaskHoganLaw
    posture_values = params['nullspace.posture']
    posture = PostureImpedance(params['nullspace.stiffness'], params['nullspace.damping'],
                               None if posture_values == [0.0] and model.dof > 1 else tuple(posture_values))
    if mode == 'hogan':
        return TaskHoganLaw(model, task, impedance, singularity, posture)
    if mode == 'force_cancel':
        return TaskForceCancelLaw(model, task, impedance, singularity, posture, params['force_cancel.coupling'])
    return TaskAdaptiveLaw(model, task, impedance, *adaptive, singularity, posture, gate,
                           params['adaptive.feedforward'])


def gate_from_parameters(params: dict, basis: FourierBasis) -> GateSettings:
    """The contact gate of the adaptive laws; refused when its times do not fit the control period and the basis."""
    gate = GateSettings(params['adaptive.contact_force_n'], params['adaptive.contact_hold_s'],
                        params['adaptive.contact_lookback_s'], params['adaptive.leak_rate'])
    gate.check_against(1.0 / params['control_rate_hz'], basis.period)
    return gate


def effort_limiter_from_parameters(params: dict, joints: int) -> EffortLimiter:
    """The limiter of ``effort_limits`` (one per joint, or one for all) and ``max_effort_rate``."""
    limits = params['effort_limits']
    if len(limits) not in (1, joints):
        raise ConfigurationError(f'parameter effort_limits needs one limit per joint ({joints} values) or one for all, '
                                 f'got {limits!r}')
    try:
        return EffortLimiter(list(limits) * joints if len(limits) == 1 else limits, params['max_effort_rate'])
    except ValueError as error:
        raise ConfigurationError(str(error)) from None


def reference_from_parameters(params: dict):
    """The paper's planar reference (x-y of the trajectory parameters), for the analyses of its plane."""
    kind = params['kind']
    center = params['center'][:2]
    if kind == 'fixed_point':
        return make_reference('fixed_point', position=center)
    if kind == 'slide':
        from fc_impedance.core.reference import PlanarPath
        return PlanarPath(pose_reference_from_parameters(params).path)
    return make_reference('circle', center=center, radius=params['radius'], period=params['period_s'],
                          start_phase=params['start_phase'])


def pose_reference_from_parameters(params: dict):
    """The trajectory node's reference (PoseReference); a 2-value centre lies in the plane z = 0."""
    from fc_impedance.core.reference import CirclePath3D, FixedPath3D, PoseReference
    from fc_impedance.core.task_space import rotation_from_rpy
    center = list(params['center'])
    if len(center) == 2:
        center.append(0.0)
    if len(center) != 3:
        raise ConfigurationError(f'parameter center needs 2 or 3 values, got {params["center"]!r}')
    rotation = rotation_from_rpy(params['orientation_rpy'])
    if params['kind'] == 'fixed_point':
        return PoseReference(FixedPath3D(center), rotation)
    if params['kind'] == 'slide':
        from fc_impedance.core.reference import SlidePath3D
        return PoseReference(SlidePath3D(center, params['slide.direction'], params['slide.distance_m'],
                                         params['slide.speed_mps'], params['slide.acceleration_mps2'],
                                         params['slide.start_s'], params['slide.hold_s']), rotation)
    return PoseReference(CirclePath3D(center, params['normal'], params['radius'], params['period_s'],
                                      params['start_phase']), rotation)
