"""URDF text rewritten for a physics engine: geometry dropped, uncommanded joints frozen, the movable joints listed.

Pure Python (xml.etree, numpy). The engine and the controller's Pinocchio model must be the *same* model: the
controller locks the uncommanded joints (a gripper's fingers) at configured positions, so the engine's URDF turns
those joints into fixed joints at the same positions instead of simulating them.
"""

import math
import xml.etree.ElementTree as ET

import numpy as np

from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.urdf_model import robot_element

#: URDF joint types with one degree of freedom.
MOVABLE_JOINT_TYPES = ('revolute', 'continuous', 'prismatic')


def rpy_to_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def matrix_to_rpy(rotation: np.ndarray) -> tuple:
    """The inverse of ``rpy_to_matrix`` (pitch in [-pi/2, pi/2])."""
    pitch = math.atan2(-rotation[2, 0], math.hypot(rotation[0, 0], rotation[1, 0]))
    if math.cos(pitch) > 1e-12:
        roll = math.atan2(rotation[2, 1], rotation[2, 2])
        yaw = math.atan2(rotation[1, 0], rotation[0, 0])
    else:  # gimbal lock: only roll - yaw (or roll + yaw) is defined; put it all in roll
        yaw = 0.0
        roll = math.atan2(-rotation[1, 2], rotation[1, 1])
    return roll, pitch, yaw


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about the unit vector ``axis`` (Rodrigues)."""
    x, y, z = axis
    skew = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * skew + (1.0 - math.cos(angle)) * (skew @ skew)


def _numbers(text, count, what):
    try:
        values = [float(v) for v in (text or '').split()]
    except ValueError:
        raise ConfigurationError(f'{what} must be {count} numbers, got {text!r}') from None
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ConfigurationError(f'{what} must be {count} finite numbers, got {text!r}')
    return values


def parse_urdf(urdf_text: str) -> ET.Element:
    """The <robot> element of a URDF string; ConfigurationError naming the parse error otherwise."""
    if not isinstance(urdf_text, str) or not urdf_text.strip():
        raise ConfigurationError('the URDF text is empty; pass the robot_description string')
    return robot_element(urdf_text, 'the URDF')


def movable_joints(root: ET.Element) -> dict:
    """{name: type} of the URDF's one-degree-of-freedom joints, in file order."""
    return {joint.get('name'): joint.get('type') for joint in root.findall('joint')
            if joint.get('type') in MOVABLE_JOINT_TYPES}


def _freeze_joint(joint: ET.Element, position: float) -> None:
    """Turn a movable joint into a fixed one whose origin includes the joint's motion at ``position``."""
    name = joint.get('name')
    origin = joint.find('origin')
    xyz = _numbers(origin.get('xyz', '0 0 0'), 3, f'joint {name} origin xyz') if origin is not None else [0.0] * 3
    rpy = _numbers(origin.get('rpy', '0 0 0'), 3, f'joint {name} origin rpy') if origin is not None else [0.0] * 3
    axis_element = joint.find('axis')
    axis = np.array(_numbers(axis_element.get('xyz', '1 0 0'), 3, f'joint {name} axis')
                    if axis_element is not None else [1.0, 0.0, 0.0])
    norm = float(np.linalg.norm(axis))
    if norm < 1e-12:
        raise ConfigurationError(f'joint {name} has a zero axis')
    axis /= norm
    rotation = rpy_to_matrix(*rpy)
    translation = np.array(xyz)
    if joint.get('type') == 'prismatic':
        translation = translation + rotation @ (axis * position)
    else:
        rotation = rotation @ axis_angle_matrix(axis, position)
    for child in list(joint):
        if child.tag not in ('parent', 'child'):
            joint.remove(child)
    joint.set('type', 'fixed')
    ET.SubElement(joint, 'origin', xyz=' '.join(repr(float(v)) for v in translation),
                  rpy=' '.join(repr(float(v)) for v in matrix_to_rpy(rotation)))


def engine_urdf(urdf_text: str, joint_names, locked_joints=None) -> tuple:
    """(URDF text without visual/collision geometry and with the uncommanded joints fixed, {locked name: position}).

    ``joint_names`` must name movable joints of the URDF; every other movable joint is frozen at
    ``locked_joints.get(name, 0.0)``. Mimic tags go with the frozen joints (each is frozen at its own position).
    """
    root = parse_urdf(urdf_text)
    movable = movable_joints(root)
    joint_names = tuple(joint_names)
    if not joint_names:
        raise ConfigurationError('joint_names is empty: name the commanded joints')
    if len(set(joint_names)) != len(joint_names):
        raise ConfigurationError(f'joint_names lists a joint twice: {list(joint_names)}')
    for name in joint_names:
        if name not in movable:
            raise ConfigurationError(f'joint {name!r} is not a movable joint of the URDF (movable: '
                                     f'{", ".join(movable) or "none"})')
    locked_joints = dict(locked_joints or {})
    for name, position in locked_joints.items():
        if name not in movable or name in joint_names:
            raise ConfigurationError(f'locked joint {name!r} is not an uncommanded movable joint of the URDF')
        if not isinstance(position, (int, float)) or not math.isfinite(position):
            raise ConfigurationError(f'locked joint {name!r} needs a finite position, got {position!r}')
    locked = {name: float(locked_joints.get(name, 0.0)) for name in movable if name not in joint_names}
    for link in root.findall('link'):
        for tag in ('visual', 'collision'):
            for element in link.findall(tag):
                link.remove(element)
    for element in root.findall('mujoco') + root.findall('gazebo') + root.findall('transmission'):
        root.remove(element)
    for joint in root.findall('joint'):
        if joint.get('name') in locked:
            _freeze_joint(joint, locked[joint.get('name')])
    return ET.tostring(root, encoding='unicode'), locked
