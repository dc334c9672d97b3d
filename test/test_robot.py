"""Any arm from its URDF: the Pinocchio model against the paper's closed form and against the mathematics,
the task-space laws against the 2-link laws (their closed loops: test_task_math.py), the builtin n-joint plant,
bad input."""

import numpy as np
import pinocchio as pin
import pytest

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.impedance import TargetImpedance
from fc_impedance.core.laws import ForceCancelLaw, FourierBasis, HoganLaw
from fc_impedance.core.reference import ReferenceSample
from fc_impedance.core.robot import RobotModel, read_description
from fc_impedance.core.task_laws import PostureImpedance, TaskForceCancelLaw, TaskHoganLaw
from fc_impedance.core.task_space import PoseSample, TaskSpace
from fc_sim.core.contact import PlaneWall, Wall
from fc_sim.core.pinocchio_plant import PinocchioPlant
from fc_sim.core.plant import ArmPlant

PANDA = 'package://example-robot-data/robots/panda_description/urdf/panda.urdf'
PANDA_JOINTS = [f'panda_joint{i}' for i in range(1, 8)]
PANDA_Q0 = np.array([0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854])


@pytest.fixture(scope='module')
def paper_robot():
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    return RobotModel(text, ['joint1', 'joint2'], 'base_link', 'tool0')


@pytest.fixture(scope='module')
def panda():
    text, _ = read_description('', PANDA)
    return RobotModel(text, PANDA_JOINTS, 'panda_link0', 'panda_hand_tcp')


def test_pinocchio_equals_the_closed_form_on_the_papers_urdf(paper_robot):
    arm = TwoLinkArm()
    rng = np.random.default_rng(7)
    for _ in range(200):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        state = paper_robot.state(q, dq)
        np.testing.assert_allclose(state.mass_matrix, arm.mass_matrix(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.nonlinear_effects, arm.coriolis_matrix(q, dq) @ dq + arm.gravity_vector(q),
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(paper_robot.gravity_torque(q), arm.gravity_vector(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.jacobian[:2], arm.jacobian(q), rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.jacobian_dot_velocity[:2], arm.jacobian_dot(q, dq) @ dq, rtol=0, atol=1e-10)
        np.testing.assert_allclose(state.position[:2], arm.forward_kinematics(q), rtol=0, atol=1e-10)
        assert abs(state.position[2]) < 1e-12  # the arm's plane is base_link's x-y plane


def test_joint_order_follows_the_joints_parameter_not_the_tree(paper_robot):
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    reversed_robot = RobotModel(text, ['joint2', 'joint1'], 'base_link', 'tool0')
    q, dq = np.array([0.3, 1.1]), np.array([-0.4, 0.9])
    straight, swapped = paper_robot.state(q, dq), reversed_robot.state(q[::-1], dq[::-1])
    np.testing.assert_allclose(swapped.mass_matrix, straight.mass_matrix[::-1, ::-1], atol=1e-14)
    np.testing.assert_allclose(swapped.jacobian, straight.jacobian[:, ::-1], atol=1e-14)
    np.testing.assert_allclose(swapped.nonlinear_effects, straight.nonlinear_effects[::-1], atol=1e-14)


def test_panda_model_properties(panda):
    """D symmetric positive definite, D' - 2C skew-symmetric (J and J' q', every row: test_task_math.py)."""
    rng = np.random.default_rng(3)
    model, data = panda.model, panda.data
    for _ in range(10):
        q = PANDA_Q0 + rng.normal(scale=0.3, size=7)
        dq = rng.normal(size=7)
        state = panda.state(q, dq)
        np.testing.assert_allclose(state.mass_matrix, state.mass_matrix.T, atol=1e-14)
        assert np.linalg.eigvalsh(state.mass_matrix).min() > 0.0
        coriolis = pin.computeCoriolisMatrix(model, data, q, dq)
        step = 1e-6
        mass_rate = (panda.state(q + step * dq, dq).mass_matrix
                     - panda.state(q - step * dq, dq).mass_matrix) / (2 * step)
        skew = mass_rate - 2.0 * coriolis
        np.testing.assert_allclose(skew, -skew.T, atol=1e-6)
        gravity_free = state.nonlinear_effects - panda.gravity_torque(q)
        np.testing.assert_allclose(gravity_free, coriolis @ dq, atol=1e-9)


@pytest.mark.parametrize('two_link, task_law', [(HoganLaw, TaskHoganLaw), (ForceCancelLaw, TaskForceCancelLaw)])
def test_task_laws_equal_the_two_link_laws(paper_robot, two_link, task_law):
    impedance = TargetImpedance.paper()
    closed_form, generic = two_link(TwoLinkArm(), impedance), task_law(paper_robot, TaskSpace('planar_xy'), impedance)
    rng = np.random.default_rng(11)
    for _ in range(50):
        q, dq = rng.uniform(0.3, 1.4, 2), rng.normal(size=2)
        p, v, a, f = (rng.normal(size=2) for _ in range(4))
        expected = closed_form.torque(0.2, q, dq, ReferenceSample(p, v, a), 100.0 * f)
        actual = generic.torque(0.2, q, dq, PoseSample(np.r_[p, 0.0], np.r_[v, 0.0], np.r_[a, 0.0]),
                                np.r_[100.0 * f, 0.0])
        np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-10)


def test_builtin_plant_for_the_papers_urdf_equals_the_closed_form_plant(paper_robot):
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    plant = PinocchioPlant(RobotModel(text, ['joint1', 'joint2'], 'base_link', 'tool0'), PlaneWall(), 4)
    reference = ArmPlant(TwoLinkArm(), Wall(), [0.0022, 1.5019])
    plant.reset([0.0022, 1.5019], [0.0, 0.0])
    touched = False
    for k in range(800):  # pushed into the wall x = 0.95 and along it
        tau = np.array([12.0 + 4.0 * np.sin(3e-3 * k), 4.0])
        plant.step(tau, 1e-3)
        reference.step(tau, 1e-3)
        force = plant.contact_force()
        touched = touched or force[0] > 0.0
        np.testing.assert_allclose(force[:2], reference.contact_wrench_scalars(), rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(plant.position, [reference.q1, reference.q2], rtol=0, atol=1e-8)
    assert touched  # the run did push on the wall


@pytest.mark.parametrize('change, message', [
    (dict(urdf_text='<robot name="x"><link'), 'not a URDF Pinocchio can read'),
    (dict(tool_frame='gripper'), "tool_frame 'gripper' is not a frame"),
    (dict(base_frame='table'), "base_frame 'table' is not a frame"),
    (dict(joints=['joint1', 'elbow']), "joint 'elbow' is not a movable joint"),
    (dict(joints=['joint1', 'joint1']), 'names a joint twice'),
    (dict(joints=[]), 'joints is empty'),
    (dict(base_frame='link1'), 'must be fixed'),
])
def test_bad_models_are_refused_with_the_reason(change, message):
    text, _ = read_description('', 'urdf/two_link_arm.urdf')
    arguments = dict(urdf_text=text, joints=['joint1', 'joint2'], base_frame='base_link', tool_frame='tool0')
    arguments.update(change)
    with pytest.raises(ConfigurationError, match=message):
        RobotModel(**arguments)


def test_uncommanded_joints_are_locked_and_tasks_need_enough_joints(panda, paper_robot):
    assert panda.dof == 7 and set(panda.locked_positions) == {'panda_finger_joint1', 'panda_finger_joint2'}
    with pytest.raises(ConfigurationError, match='both commanded and locked'):
        text, _ = read_description('', PANDA)
        RobotModel(text, PANDA_JOINTS, 'panda_link0', 'panda_hand_tcp', {'panda_joint7': 0.0})
    with pytest.raises(ConfigurationError, match='has 6 coordinates but the arm commands only 2'):
        TaskForceCancelLaw(paper_robot, TaskSpace('pose'), TargetImpedance(*(np.ones(6),) * 3))
    with pytest.raises(ConfigurationError, match='unknown task'):
        TaskSpace('joint')


def test_fourier_basis_is_shared_with_the_two_link_law():
    """The task-space adaptive law uses the 2-link law's FourierBasis (one basis, one reading of the paper)."""
    from fc_impedance.core import task_laws
    assert task_laws.FourierBasis is FourierBasis


@pytest.mark.parametrize('gain', ['damping', 'stiffness'])
def test_an_impedance_that_overflows_is_refused_naming_the_values(gain):
    """[1e308, 1e308] used to be refused as 'array must not contain infs or NaNs' from deep inside."""
    values = {'inertia': [0.15, 0.15], 'damping': [100.0, 100.0], 'stiffness': [3000.0, 3000.0]}
    values[gain] = [1.0e308, 1.0e308]
    from fc_impedance.core.errors import ImpedanceError
    with pytest.raises(ImpedanceError, match=r'overflows the float range.*1e\+308'):
        TargetImpedance(values['inertia'], values['damping'], values['stiffness'])


def test_pose_references_as_tuples_are_the_arrays_bit_for_bit():
    """The trajectory node publishes sample_pose_tuples; the offline runner uses sample_pose: the same bits."""
    from fc_impedance.core.reference import CirclePath3D, FixedPath3D, PoseReference

    for path in (CirclePath3D((0.5, 0.0, 0.5), (0.0, -1.0, 0.0), 0.1, 10.0, 0.3),
                 CirclePath3D((0.1, -0.2, 0.3), (0.3, 0.4, 0.5), 0.25, 3.0), FixedPath3D((0.4, 0.1, -0.2))):
        reference = PoseReference(path)
        for t in (0.0, 0.001, 0.123, 2.5, 7.77, 1e4 / 3):
            sample = reference.sample_pose(t)
            assert reference.sample_pose_tuples(t) == (tuple(sample.position.tolist()),
                                                       tuple(sample.velocity.tolist()),
                                                       tuple(sample.acceleration.tolist()))


def test_singular_and_near_singular_configurations_are_refused_with_the_numbers(panda, tmp_path):
    """Bad input: a null-space posture or a scenario start where Λ = (J D^-1 J^T)^-1 does not exist, or
    where the manipulability is below the singularity threshold, is refused at load with the reason."""
    import yaml
    from conftest import CONFIG

    from fc_impedance.core.errors import SingularConfigurationError
    from fc_sim.core.scenario import load_scenario

    impedance = TargetImpedance(*(np.ones(6),) * 3)
    stretched = (0.0,) * 7  # the arm straight up: the wrist's axes line up
    with pytest.raises(SingularConfigurationError, match=r"task 'pose' is singular at the null-space posture"):
        TaskForceCancelLaw(panda, TaskSpace('pose'), impedance, posture=PostureImpedance(posture=stretched))
    near = (0.0, 0.0, 0.0, -0.1, 0.0, 1.0, 0.0)  # manipulability 0.0027, threshold 0.02
    with pytest.raises(SingularConfigurationError, match=r'near-singular .* manipulability .* = 0.00269, below '
                                                         r'singularity.threshold 0.02'):
        TaskHoganLaw(panda, TaskSpace('pose'), impedance, posture=PostureImpedance(posture=near))
    TaskForceCancelLaw(panda, TaskSpace('pose'), impedance, posture=PostureImpedance(posture=tuple(PANDA_Q0)))
    TaskForceCancelLaw(panda, TaskSpace('position'), TargetImpedance(*(np.ones(3),) * 3),
                       posture=PostureImpedance(posture=near))  # the position task alone is regular there
    document = yaml.safe_load((CONFIG / 'panda_wall_force_cancel.yaml').read_text())
    document['simulator']['ros__parameters']['initial_positions'] = list(stretched)
    path = tmp_path / 'stretched.yaml'
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(SingularConfigurationError, match=r'stretched.yaml: .* singular at the initial posture'):
        load_scenario(path)
