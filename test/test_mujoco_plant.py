"""MujocoPlant: the contact means what the wall says, the dynamics are the URDF's, the paper's runs carry over."""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import fsolve

from fc_impedance.core.errors import ConfigurationError, DivergenceError
from fc_sim.core.contact import PlaneWall
from fc_sim.core.example_robots import example_robot_urdf
from fc_sim.core.mujoco_plant import MujocoPlant
from fc_sim.core.plants import PAPER_URDF, paper_mujoco_plant
from fc_sim.core.runner import run_scenario
from fc_sim.core.scenario import load_scenario

PAPER_JOINTS = ('joint1', 'joint2')
PANDA_JOINTS = tuple(f'panda_joint{i}' for i in range(1, 8))
PANDA_FINGERS = {'panda_finger_joint1': 0.02, 'panda_finger_joint2': 0.02}
PANDA_READY = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
FAR_WALL = PlaneWall((50.0, 0.0, 0.0), (1.0, 0.0, 0.0))


@pytest.fixture(scope='module')
def paper_urdf():
    return PAPER_URDF.read_text()


@pytest.fixture(scope='module')
def panda_urdf():
    return example_robot_urdf().read_text()


def paper_plant(urdf, wall=FAR_WALL, **options):
    return MujocoPlant(urdf, PAPER_JOINTS, 'base_link', 'tool0', (0.0, 0.0, 0.0), wall, **options)


def panda_plant(urdf, wall=FAR_WALL, **options):
    return MujocoPlant(urdf, PANDA_JOINTS, 'panda_link0', 'panda_hand_tcp', (0.0, 0.0, 0.0), wall,
                       locked_joints=PANDA_FINGERS, **options)


def paper_ik(x, y):
    """Joint angles (elbow up) putting the paper's tool at (x, y) in base_link."""
    def residual(q):
        return [0.75 * math.cos(q[0]) + 0.75 * math.cos(q[0] + q[1]) - x,
                0.75 * math.sin(q[0]) + 0.75 * math.sin(q[0] + q[1]) - y]
    q, _, converged, _ = fsolve(residual, [0.2, 1.5], full_output=True)
    assert converged == 1
    return q


def drive_to(plant, target, steps, stiffness, damping, posture=None):
    """Cartesian PD of the contact point towards ``target`` (base frame) plus gravity compensation (MuJoCo's own
    bias forces), and a weak joint posture hold for redundant arms: a test driver, not a control law under test."""
    for _ in range(steps):
        jacobian = plant.contact_jacobian()
        velocity = jacobian @ plant.velocity
        force = stiffness * (np.asarray(target(plant.time)) - plant.contact_point()) - damping * velocity
        torque = plant.bias_torque() + jacobian.T @ force
        if posture is not None:
            torque = torque + 5.0 * (posture - plant.position) - 1.0 * plant.velocity
        plant.step(torque, plant.control_period)


# --- force vs penetration ---------------------------------------------------------------------------------------
@pytest.mark.parametrize('height', [0.6, 0.8, 1.0, 1.1])
def test_paper_arm_wall_force_is_stiffness_times_penetration_at_rest(paper_urdf, height):
    wall = PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0), 5.0e4)
    plant = paper_plant(paper_urdf, wall)
    for push in (5.0, 20.0, 100.0, 300.0):
        plant.reset(paper_ik(0.949, height), (0.0, 0.0))
        target = (0.95 + push / 3000.0, height, 0.0)
        drive_to(plant, lambda t, target=target: target, 1000, 3000.0, 150.0)
        np.testing.assert_allclose(plant.velocity, 0.0, atol=1e-6)  # settled
        depth = wall.penetration(plant.contact_point())
        assert depth > 0.0
        force = plant.contact_force()
        np.testing.assert_allclose(force[0], wall.stiffness * depth, rtol=1e-2)
        np.testing.assert_allclose(force[1:], 0.0, atol=1e-9)


@pytest.mark.parametrize('normal', [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, -1.0), (0.6, 0.0, -0.8)])
def test_panda_wall_force_is_stiffness_times_penetration_under_steady_pushes(panda_urdf, normal):
    normal = np.asarray(normal)
    probe = panda_plant(panda_urdf)
    probe.reset(PANDA_READY, np.zeros(7))
    start = probe.contact_point()
    wall = PlaneWall(tuple(start + 0.002 * normal), tuple(normal), 2.0e4)
    plant = panda_plant(panda_urdf, wall)
    for push in (5.0, 30.0, 100.0):
        plant.reset(PANDA_READY, np.zeros(7))
        target = start + normal * (0.002 + push / 2000.0)
        drive_to(plant, lambda t, target=target: target, 1500, 2000.0, 80.0, posture=PANDA_READY)
        depth = wall.penetration(plant.contact_point())
        assert depth > 1e-4
        force = plant.contact_force()
        np.testing.assert_allclose(force @ normal, wall.stiffness * depth, rtol=1e-2)
        np.testing.assert_allclose(force - (force @ normal) * normal, 0.0, atol=1e-9)


def test_wall_damping_adds_damping_times_normal_speed_in_motion(paper_urdf):
    wall = PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0), 5.0e4, damping=200.0)
    plant = paper_plant(paper_urdf, wall)
    plant.reset(paper_ik(0.94, 0.9), (0.0, 0.0))
    checked = 0
    for _ in range(300):  # the tool runs into the wall and bounces on it
        drive_to(plant, lambda t: (0.99, 0.9, 0.0), 1, 3000.0, 20.0)
        depth = wall.penetration(plant.contact_point())
        if depth > 2e-4:
            normal_speed = plant.contact_point_velocity()[0]
            expected = wall.stiffness * depth + wall.damping * normal_speed
            if expected > 1.0:
                np.testing.assert_allclose(plant.contact_force()[0], expected, rtol=1e-2)
                checked += 1
    assert checked > 50


def test_no_force_out_of_contact(paper_urdf):
    plant = paper_plant(paper_urdf, PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0)))
    plant.reset(paper_ik(0.9499, 1.0), (0.0, 0.0))
    np.testing.assert_array_equal(plant.contact_force(), 0.0)


# --- friction ---------------------------------------------------------------------------------------------------
def slide_along_wall(plant, height):
    """Press the paper's tool into the wall (about 90 N) while dragging it up along the wall."""
    plant.reset(paper_ik(0.949, height), (0.0, 0.0))
    forces = []
    for _ in range(400):
        drive_to(plant, lambda t: (0.98, height + 0.5 * t, 0.0), 1, 3000.0, 150.0)
        forces.append(plant.contact_force())
    return np.array(forces)


def test_smooth_wall_has_no_tangential_force(paper_urdf):
    forces = slide_along_wall(paper_plant(paper_urdf, PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0), 5.0e4)), 0.8)
    assert forces[:, 0].max() > 50.0
    np.testing.assert_allclose(forces[:, 1:], 0.0, atol=1e-9)


def test_friction_gives_a_tangential_force_inside_the_coulomb_cone(paper_urdf):
    friction = 0.3
    wall = PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0), 5.0e4, friction=friction)
    forces = slide_along_wall(paper_plant(paper_urdf, wall), 0.8)
    normal, tangential = forces[:, 0], np.linalg.norm(forces[:, 1:], axis=1)
    assert normal.max() > 50.0
    # the wall is dragged along with the tool (+y) while it slides
    sliding = tangential > 0.5 * friction * normal
    assert sliding.sum() > 100
    assert np.all(forces[sliding, 1] > 0.0)
    assert np.all(tangential <= friction * normal * (1.0 + 1e-6) + 1e-9)


# --- dynamics: the URDF's model, as Pinocchio reads it ----------------------------------------------------------
def pinocchio_model(urdf, locked):
    full = pin.buildModelFromXML(urdf)
    if not locked:
        return full
    reference = pin.neutral(full)
    for name, position in locked.items():
        reference[full.joints[full.getJointId(name)].idx_q] = position
    return pin.buildReducedModel(full, [full.getJointId(name) for name in locked], reference)


def mujoco_acceleration(plant, q, dq, tau):
    plant.reset(q, dq)
    return plant.acceleration(tau)


@pytest.mark.parametrize('robot', ['paper', 'panda'])
def test_free_space_acceleration_equals_pinocchio_aba(paper_urdf, panda_urdf, robot):
    urdf, build, joints, locked = ((paper_urdf, paper_plant, PAPER_JOINTS, {}) if robot == 'paper'
                                   else (panda_urdf, panda_plant, PANDA_JOINTS, PANDA_FINGERS))
    plant = build(urdf)
    model = pinocchio_model(urdf, locked)
    assert [model.names[i] for i in range(1, model.njoints)] == list(joints)
    data = model.createData()
    rng = np.random.default_rng(10)
    for _ in range(30):
        q, dq, tau = rng.uniform(-1.5, 1.5, len(joints)), rng.uniform(-2, 2, len(joints)), rng.uniform(-20, 20,
                                                                                                         len(joints))
        expected = pin.aba(model, data, q, dq, tau)
        np.testing.assert_allclose(mujoco_acceleration(plant, q, dq, tau), expected, rtol=1e-9,
                                   atol=1e-9 * np.abs(expected).max())


def test_locked_fingers_and_tool_frame_sit_where_pinocchio_puts_them(panda_urdf):
    plant = panda_plant(panda_urdf)
    model = pinocchio_model(panda_urdf, PANDA_FINGERS)
    data = model.createData()
    q = np.array([0.3, -0.5, 0.2, -2.0, 0.4, 1.8, -0.6])
    plant.reset(q, np.zeros(7))
    pin.framesForwardKinematics(model, data, q)
    for link in ('panda_hand_tcp', 'panda_leftfinger', 'panda_rightfinger'):
        np.testing.assert_allclose(plant.link_position(link), data.oMf[model.getFrameId(link)].translation, atol=1e-12)
    np.testing.assert_allclose(plant.contact_point(), data.oMf[model.getFrameId('panda_hand_tcp')].translation,
                               atol=1e-12)


def test_armature_damping_and_friction_change_the_dynamics_as_they_should(paper_urdf):
    armature, damping, friction = np.array([0.05, 0.02]), np.array([0.3, 0.1]), np.array([0.5, 0.4])
    model = pinocchio_model(paper_urdf, {})
    model.armature = armature
    data = model.createData()
    rng = np.random.default_rng(3)
    with_armature = paper_plant(paper_urdf, armature=armature)
    with_damping = paper_plant(paper_urdf, joint_damping=damping)
    with_friction = paper_plant(paper_urdf, joint_friction=friction)
    bare = pinocchio_model(paper_urdf, {})
    bare_data = bare.createData()
    for _ in range(10):
        q, tau = rng.uniform(-1.5, 1.5, 2), rng.uniform(-10, 10, 2)
        dq = rng.uniform(0.2, 2.0, 2) * rng.choice([-1.0, 1.0], 2)  # moving: friction is kinetic
        np.testing.assert_allclose(mujoco_acceleration(with_armature, q, dq, tau), pin.aba(model, data, q, dq, tau),
                                   rtol=1e-9)
        np.testing.assert_allclose(mujoco_acceleration(with_damping, q, dq, tau),
                                   pin.aba(bare, bare_data, q, dq, tau - damping * dq), rtol=1e-9)
        # MuJoCo's frictionloss is a constraint in [-F, F] pulling q'' towards -b q' (b about 100 /s by default):
        # Coulomb's -F sign(q') exactly when that pull saturates, i.e. for a small net torque at speed.
        balanced = pin.rnea(bare, bare_data, q, dq, np.zeros(2)) + rng.uniform(-0.2, 0.2, 2)
        np.testing.assert_allclose(mujoco_acceleration(with_friction, q, 4.0 * dq, balanced),
                                   pin.aba(bare, bare_data, q, 4.0 * dq, balanced - friction * np.sign(dq)),
                                   rtol=1e-9)
        assert np.all(np.abs(with_friction.data.qfrc_constraint) <= friction + 1e-12)


# --- the paper's three scenarios, closed loop on MuJoCo ---------------------------------------------------------
@pytest.mark.parametrize('name, paper_peak', [('case1_hogan', 141.63), ('case1_force_cancel', 157.73),
                                              ('case2_adaptive', 139.61)])
def test_paper_scenarios_on_mujoco_peak_like_the_builtin_plant(name, paper_peak):
    scenario = load_scenario(f'config/{name}.yaml')
    builtin = run_scenario(scenario)
    on_mujoco = run_scenario(scenario, plant=paper_mujoco_plant(scenario))
    builtin_peak = builtin.wrench[:, 0].max()
    np.testing.assert_allclose(builtin_peak, paper_peak, rtol=1e-4)
    np.testing.assert_allclose(on_mujoco.wrench[:, 0].max(), builtin_peak, rtol=1e-2)
    np.testing.assert_allclose(on_mujoco.wrench[:, 1], 0.0, atol=1e-9)
    np.testing.assert_allclose(on_mujoco.x, builtin.x, atol=1e-4)
    assert on_mujoco.t.shape == builtin.t.shape and on_mujoco.mode == builtin.mode


# --- bad input --------------------------------------------------------------------------------------------------
def test_refuses_urdf_that_does_not_parse():
    with pytest.raises(ConfigurationError, match='not well-formed XML'):
        MujocoPlant('<robot><link', PAPER_JOINTS, 'base_link', 'tool0')


def test_refuses_urdf_mujoco_cannot_compile(paper_urdf):
    massless = paper_urdf.replace('<mass value="0.5"/>', '<mass value="0"/>')
    with pytest.raises(ConfigurationError, match='MuJoCo cannot compile the URDF'):
        paper_plant(massless)


@pytest.mark.parametrize('base, tool, match', [('nowhere', 'tool0', "base_frame 'nowhere' is not a link"),
                                               ('base_link', 'flange', "tool_frame 'flange' is not a link"),
                                               ('link1', 'tool0', "base_frame 'link1' moves"),
                                               ('base_link', 'wall', "tool_frame 'wall' cannot move")])
def test_refuses_frames_not_in_the_model(paper_urdf, base, tool, match):
    with pytest.raises(ConfigurationError, match=match):
        MujocoPlant(paper_urdf, PAPER_JOINTS, base, tool)


@pytest.mark.parametrize('joints, locked, match', [(('joint1', 'joint3'), None, "'joint3' is not a movable joint"),
                                                   (('joint1', 'world_to_wall'), None, 'not a movable joint'),
                                                   (('joint1',), {'joint1': 0.0}, 'not an uncommanded'),
                                                   (('joint1',), {'joint2': math.nan}, 'finite position')])
def test_refuses_joints_not_in_the_model(paper_urdf, joints, locked, match):
    with pytest.raises(ConfigurationError, match=match):
        MujocoPlant(paper_urdf, joints, 'base_link', 'tool0', locked_joints=locked)


def test_refuses_a_wall_too_stiff_for_the_time_step(paper_urdf):
    too_stiff = PlaneWall((0.95, 0.0, 0.0), (1.0, 0.0, 0.0), 1e8)
    with pytest.raises(ConfigurationError, match='too stiff for the MuJoCo step'):
        paper_plant(paper_urdf, too_stiff, substeps=1)
    paper_plant(paper_urdf, too_stiff, substeps=40)  # a step 40 times shorter integrates it


def test_divergence_raises_and_leaves_the_last_finite_state(paper_urdf):
    plant = paper_plant(paper_urdf, max_joint_speed=10.0)
    plant.reset((0.3, 1.0), (0.0, 0.0))
    plant.step((0.0, 0.0), 1e-3)
    q, dq, time = plant.position, plant.velocity, plant.time
    with pytest.raises(DivergenceError, match='diverged at t = 0.0020 s'):
        for _ in range(100):
            plant.step((1e5, -1e5), 1e-3)
            q, dq, time = plant.position, plant.velocity, plant.time
    np.testing.assert_array_equal(plant.position, q)
    np.testing.assert_array_equal(plant.velocity, dq)
    assert plant.time == time and np.all(np.isfinite(plant.contact_point()))


def test_refuses_bad_torque_state_and_step(paper_urdf):
    plant = paper_plant(paper_urdf)
    with pytest.raises(ConfigurationError, match='torque must be finite'):
        plant.step((math.nan, 0.0), 1e-3)
    with pytest.raises(ConfigurationError, match='torque must be 2 numbers'):
        plant.step((1.0, 2.0, 3.0), 1e-3)
    with pytest.raises(ConfigurationError, match='control period of 0.001 s'):
        plant.step((0.0, 0.0), 2e-3)
    with pytest.raises(ConfigurationError, match='reset state must be finite'):
        plant.reset((math.inf, 0.0), (0.0, 0.0))
    with pytest.raises(ConfigurationError, match='reset needs 2 positions'):
        plant.reset((0.0,), (0.0, 0.0))
    np.testing.assert_array_equal(plant.position, 0.0)
    plant.step((0.0, 0.0), 1e-3)  # still usable
    assert np.all(np.isfinite(plant.position))
