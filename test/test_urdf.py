"""urdf/two_link_arm.urdf is the paper's arm: checked with an independent parser (urdf_parser_py), against the core's
model (ArmParameters defaults, TwoLinkArm forward kinematics) and through fc_impedance.core.urdf_model."""

import math
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from urdf_parser_py.urdf import URDF

from fc_impedance.core.arm import ArmParameters, TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.urdf_model import arm_parameters_from_urdf, plane_to_world, rpy_matrix, world_to_plane

URDF_PATH = Path(__file__).resolve().parents[1] / 'urdf' / 'two_link_arm.urdf'


@pytest.fixture(scope='module')
def robot():
    return URDF.from_xml_file(str(URDF_PATH))


def _transform(xyz, rpy):
    matrix = np.eye(4)
    matrix[:3, :3] = rpy_matrix(*rpy)
    matrix[:3, 3] = xyz
    return matrix


def _axis_rotation(axis, angle):
    """Rodrigues' formula, written here so the check does not rely on the module under test."""
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    matrix = np.eye(4)
    matrix[:3, :3] = np.eye(3) + math.sin(angle) * cross + (1.0 - math.cos(angle)) * cross @ cross
    return matrix


def _world_pose(robot, link, q):
    """Pose of ``link`` in world from urdf_parser_py's joint chain, joints ``joint1``, ``joint2`` at q."""
    angles = dict(zip(('joint1', 'joint2'), q, strict=True))
    pose = np.eye(4)
    for name in robot.get_chain(robot.get_root(), link, links=False):
        joint = robot.joint_map[name]
        pose = pose @ _transform(joint.origin.xyz, joint.origin.rpy)
        if joint.type != 'fixed':
            pose = pose @ _axis_rotation(joint.axis, angles[name])
    return pose


def test_the_chain_is_world_base_joint1_joint2_tool0(robot):
    assert robot.get_root() == 'world'
    chain = robot.get_chain('world', 'tool0', links=False)
    assert chain == ['world_to_base_link', 'joint1', 'joint2', 'link2_to_tool0']
    moving = [name for name in chain if robot.joint_map[name].type != 'fixed']
    assert moving == ['joint1', 'joint2']
    assert robot.joint_map['joint1'].parent == 'base_link' and robot.joint_map['joint2'].parent == 'link1'
    for name in moving:
        joint = robot.joint_map[name]
        assert joint.type == 'revolute'
        np.testing.assert_allclose(joint.axis, [0.0, 0.0, 1.0])
        assert joint.limit.effort >= 600.0 and joint.limit.velocity == 10.0
        np.testing.assert_allclose([joint.limit.lower, joint.limit.upper], [-math.pi, math.pi])


def test_links_carry_the_papers_masses_lengths_centres_of_mass_and_inertias(robot):
    paper = ArmParameters()
    for index, link in enumerate(('link1', 'link2')):
        inertial = robot.link_map[link].inertial
        assert inertial.mass == paper.link_masses[index]
        np.testing.assert_allclose(inertial.origin.xyz, [paper.com_distances[index], 0.0, 0.0])
        np.testing.assert_allclose(inertial.origin.rpy, [0.0, 0.0, 0.0])
        assert inertial.inertia.izz == paper.link_inertias[index]
        tensor = np.array(inertial.inertia.to_matrix())
        moments = np.linalg.eigvalsh(tensor)
        assert moments.min() > 0.0 and 2.0 * moments.max() <= moments.sum()  # positive, triangle inequality
    np.testing.assert_allclose(robot.joint_map['joint2'].origin.xyz, [paper.link_lengths[0], 0.0, 0.0])
    np.testing.assert_allclose(robot.joint_map['link2_to_tool0'].origin.xyz, [paper.link_lengths[1], 0.0, 0.0])


def test_urdf_model_reads_back_the_papers_arm_from_path_str_text_and_bytes():
    paper = ArmParameters()
    text = URDF_PATH.read_text()
    for source in (URDF_PATH, str(URDF_PATH), text, text.encode()):
        assert arm_parameters_from_urdf(source) == paper


def test_the_plane_is_vertical_with_gravity_along_paper_minus_y(robot):
    base = _world_pose(robot, 'base_link', (0.0, 0.0))
    np.testing.assert_allclose(base[:3, :3] @ [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], atol=1e-12)  # paper x = world x
    np.testing.assert_allclose(base[:3, :3] @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-12)  # paper y = world z
    np.testing.assert_allclose(base[:3, :3] @ robot.joint_map['joint1'].axis, [0.0, -1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(plane_to_world([0.3, -0.7]), [0.3, 0.0, -0.7])
    np.testing.assert_allclose(world_to_plane([0.3, 5.0, -0.7]), [0.3, -0.7])


def test_forward_kinematics_of_the_urdf_chain_equals_the_core_model_in_the_world_plane(robot):
    arm = TwoLinkArm()
    rng = np.random.default_rng(11)
    samples = [(0.0022, 1.5019), (0.0, 0.0), (math.pi / 2, 0.0), (0.3, -2.0)] + list(rng.uniform(-3, 3, (20, 2)))
    for q in samples:
        tool = _world_pose(robot, 'tool0', q)[:3, 3]
        x, y = arm.forward_kinematics(q)
        np.testing.assert_allclose(tool, [x, 0.0, y], atol=1e-12)
        np.testing.assert_allclose(tool, plane_to_world(arm.forward_kinematics(q)), atol=1e-12)
        elbow = _world_pose(robot, 'link2', q)[:3, 3]
        np.testing.assert_allclose(elbow, [0.75 * math.cos(q[0]), 0.0, 0.75 * math.sin(q[0])], atol=1e-12)
    # The paper's start: the end effector at (0.80, 0.75) m, i.e. 0.75 m above the base in the world.
    np.testing.assert_allclose(_world_pose(robot, 'tool0', (0.0022, 1.5019))[:3, 3], [0.80, 0.0, 0.75], atol=2e-3)


def test_the_wall_is_the_plane_x_0p95_across_the_reference_circle(robot):
    assert robot.get_chain('world', 'wall', links=False) == ['world_to_wall']
    pose = _world_pose(robot, 'wall', (0.0, 0.0))
    collision = robot.link_map['wall'].collision
    centre = pose[:3, :3] @ collision.origin.xyz + pose[:3, 3]
    size = np.asarray(collision.geometry.size)
    low, high = centre - size / 2.0, centre + size / 2.0
    assert low[0] == pytest.approx(0.95)  # the surface the arm touches
    assert low[2] <= 0.8 and high[2] >= 1.2  # paper y of the circle: 0.8 .. 1.2 m
    assert low[1] < 0.0 < high[1]


def _mutated(change) -> str:
    root = ET.fromstring(URDF_PATH.read_text())
    change(root)
    return ET.tostring(root, encoding='unicode')


def _joint(root, name):
    return next(element for element in root.findall('joint') if element.get('name') == name)


def _link(root, name):
    return next(element for element in root.findall('link') if element.get('name') == name)


def _add_tool_mass(root):
    inertial = ET.SubElement(_link(root, 'tool0'), 'inertial')
    ET.SubElement(inertial, 'mass', value='0.1')
    ET.SubElement(inertial, 'inertia', ixx='0', ixy='0', ixz='0', iyy='0', iyz='0', izz='0.001')


def test_masses_fixed_to_link2_are_lumped_into_it():
    params = arm_parameters_from_urdf(_mutated(_add_tool_mass))
    com = (0.5 * 0.375 + 0.1 * 0.75) / 0.6
    assert params.link_masses == pytest.approx((0.5, 0.6))
    assert params.com_distances == pytest.approx((0.375, com))
    assert params.link_inertias[1] == pytest.approx(0.0234 + 0.001 + 0.5 * (0.375 - com) ** 2 + 0.1 * (0.75 - com) ** 2)


def _set(path_parts, **attributes):
    def change(root):
        kind, name, *child = path_parts
        element = _joint(root, name) if kind == 'joint' else _link(root, name)
        for tag in child:
            element = element.find(tag)
        element.attrib.update(attributes)
    return change


def _add_third_joint(root):
    ET.SubElement(root, 'link', name='link3')
    joint = ET.SubElement(root, 'joint', name='joint3', type='revolute')
    ET.SubElement(joint, 'parent', link='link2')
    ET.SubElement(joint, 'child', link='link3')


@pytest.mark.parametrize('change, message', [
    (_set(('joint', 'joint2'), type='prismatic'), 'must be revolute or continuous'),
    (_set(('joint', 'joint2', 'axis'), xyz='0 0 -1'), 'would mirror the angle'),
    (_set(('joint', 'joint1', 'axis'), xyz='0 1 0'), 'must turn about its own +z axis'),
    (_set(('joint', 'joint2', 'origin'), xyz='0.75 0.1 0'), 'must lie on the +x axis of link'),
    (_set(('joint', 'joint2', 'origin'), rpy='0 0 0.3'), 'must lie on the +x axis of link'),
    (_set(('joint', 'joint1', 'origin'), xyz='0.2 0 0'), 'must sit at the origin of its parent link'),
    (_set(('joint', 'joint2', 'parent'), link='base_link'), 'not a serial chain'),
    (_set(('joint', 'joint2'), name='elbow'), "no joint named 'joint2'"),
    (_set(('joint', 'link2_to_tool0', 'origin'), xyz='0.75 0.05 0'), "tool link 'tool0' must lie on the +x axis"),
    (_set(('joint', 'link2_to_tool0'), type='revolute'), "must be fixed to link 'link2'"),
    (_set(('link', 'link1', 'inertial', 'origin'), xyz='0.375 0.02 0'), 'centre of mass of link'),
    (_set(('link', 'link2', 'inertial', 'mass'), value='0'), "link 'link2' has no mass"),
    (_set(('link', 'link2', 'inertial', 'mass'), value='heavy'), '<mass>: value must be a number'),
    (_add_third_joint, 'not a 2R arm'),
    (lambda root: root.remove(_link(root, 'tool0')), 'undefined link'),
])
def test_a_urdf_that_is_not_the_planar_2r_chain_is_refused_with_what_to_change(change, message):
    with pytest.raises(ConfigurationError, match=re.escape(message)):
        arm_parameters_from_urdf(_mutated(change))


def test_unreadable_and_malformed_urdf_say_so(tmp_path):
    with pytest.raises(ConfigurationError, match='cannot read URDF'):
        arm_parameters_from_urdf(tmp_path / 'missing.urdf')
    with pytest.raises(ConfigurationError, match='not well-formed XML'):
        arm_parameters_from_urdf('<robot name="x"><link name="a"></robot>')
    with pytest.raises(ConfigurationError, match='root element must be <robot>'):
        arm_parameters_from_urdf('<sdf/>')
    with pytest.raises(ConfigurationError, match='no link named'):
        arm_parameters_from_urdf(URDF_PATH, tool_link='flange')
