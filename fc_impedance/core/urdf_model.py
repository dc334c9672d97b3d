"""The arm model from a URDF: ``arm_parameters_from_urdf`` reads a planar 2R chain into ``ArmParameters``.

Pure Python (xml.etree and numpy), no ROS. The package's own description is ``urdf/two_link_arm.urdf`` (installed to
``share/fc_impedance/urdf``): the paper's arm and wall.

What the URDF must be (each violation is a ConfigurationError that names the element and says what to change):
- two revolute (or continuous) joints, by default ``joint1`` and ``joint2``, each turning about its own +z axis;
- a serial chain: joint2's parent link is joint1's child link (link 1);
- joint 1 at the origin of its parent's frame, which is the plane of motion (an offset along z, the joint axis, is
  allowed), unrotated: q1 is then measured from that frame's x axis, as in the paper;
- joint 2 unrotated, on link 1's x axis: l1 is its distance from joint 1;
- the tool link (default ``tool0``) rigidly attached to link 2 (fixed joints only), on link 2's x axis: l2 is its
  distance from joint 2;
- no further moving joint below link 2.
Each link's mass, centre of mass and inertia are its own ``<inertial>`` plus those of the links fixed to it (lumped,
with the parallel-axis theorem); lc is the centre of mass along the link's x axis (it must lie on that axis) and I is
the inertia about z through that centre of mass. Gravity is not part of a URDF: it stays the given value (9.81).

The plane convention of ``two_link_arm.urdf``: the paper's arm moves in the vertical x-y plane with gravity along
-y, ROS has gravity along -z of ``world``. The fixed joint world -> base_link is +90 degrees about world x, so
paper x = world x, paper y = world z, and the joint axes (paper z) are world -y; the paper's point (x, y) is the
world point (x, 0, y) (``plane_to_world``), and a positive q1 turns world x towards world z.
"""

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from fc_impedance.core.arm import ArmParameters
from fc_impedance.core.errors import ConfigurationError

#: Lengths (m) and angles (rad) below this count as zero when checking that the chain is planar.
TOLERANCE = 1e-6

#: world = PLANE_TO_WORLD @ [x, y] for the paper's plane point (x, y) in two_link_arm.urdf (base_link at the origin).
PLANE_TO_WORLD = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
PLANE_TO_WORLD.setflags(write=False)


def plane_to_world(point) -> np.ndarray:
    """World coordinates (x, y, z) of the paper's plane point (x, y), for two_link_arm.urdf: (x, 0, y)."""
    return PLANE_TO_WORLD @ np.asarray(point, dtype=float)


def world_to_plane(point) -> np.ndarray:
    """The paper's plane coordinates (x, y) of a world point (x, y, z) of two_link_arm.urdf: (x, z)."""
    return PLANE_TO_WORLD.T @ np.asarray(point, dtype=float)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw),
                              math.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def arm_parameters_from_urdf(path_or_text, joint_names=('joint1', 'joint2'), tool_link: str = 'tool0',
                             gravity: float = ArmParameters.gravity) -> ArmParameters:
    """ArmParameters of the planar 2R chain ``joint_names`` -> ``tool_link`` in a URDF file or URDF text.

    ``path_or_text``: a path (str or Path) or the XML itself (a str starting with '<', or bytes).
    """
    root, source = _parse(path_or_text)
    if len(joint_names) != 2:
        raise ConfigurationError(f'{source}: the arm has 2 joints; got joint_names {list(joint_names)}')
    model = _Urdf(root, source)
    first, second = (model.joint(name) for name in joint_names)
    for joint in (first, second):
        model.check_revolute_about_z(joint)
    link1, link2 = first.child, second.child
    if second.parent != link1:
        raise ConfigurationError(f"{source}: not a serial chain: joint {second.name!r}'s parent link is "
                                 f"{second.parent!r}, but joint {first.name!r}'s child link is {link1!r}")

    if np.linalg.norm(first.xyz[:2]) > TOLERANCE or np.abs(first.rpy).max() > TOLERANCE:
        raise ConfigurationError(
            f'{source}: joint {first.name!r} must sit at the origin of its parent link {first.parent!r} (the plane of '
            f'motion; an offset along z is allowed), unrotated: got origin xyz {first.xyz.tolist()}, rpy '
            f'{first.rpy.tolist()}. Move any offset or rotation into the joint that places {first.parent!r}')
    if np.abs(second.rpy).max() > TOLERANCE or abs(second.xyz[1]) > TOLERANCE or second.xyz[0] <= 0.0:
        raise ConfigurationError(
            f'{source}: joint {second.name!r} must lie on the +x axis of link {link1!r} (origin xyz = [l1, 0, z], '
            f'rpy = 0), got xyz {second.xyz.tolist()}, rpy {second.rpy.tolist()}')
    length1 = float(second.xyz[0])

    tool_in_link2 = model.fixed_transform(link2, tool_link)
    tool = tool_in_link2[:3, 3]
    if abs(tool[1]) > TOLERANCE or tool[0] <= 0.0:
        raise ConfigurationError(
            f'{source}: the tool link {tool_link!r} must lie on the +x axis of link {link2!r} (at [l2, 0, z]), '
            f'got {tool.tolist()}')
    length2 = float(tool[0])

    model.check_no_moving_joint_below(link1, allowed=second.name)
    model.check_no_moving_joint_below(link2)
    mass1, com1, inertia1 = model.lumped_inertial(link1)
    mass2, com2, inertia2 = model.lumped_inertial(link2)
    for link, com in ((link1, com1), (link2, com2)):
        if abs(com[1]) > TOLERANCE or com[0] <= 0.0:
            raise ConfigurationError(
                f'{source}: the centre of mass of link {link!r} must lie on its +x axis (the line from its joint to '
                f'the next), got {com.tolist()} in the link frame')
    try:
        return ArmParameters(link_masses=(mass1, mass2), link_lengths=(length1, length2),
                             com_distances=(float(com1[0]), float(com2[0])), link_inertias=(inertia1, inertia2),
                             gravity=gravity)
    except ConfigurationError as error:
        raise ConfigurationError(f'{source}: {error}') from None


def _parse(path_or_text):
    if isinstance(path_or_text, bytes):
        text, source = path_or_text, 'URDF text'
    elif isinstance(path_or_text, str) and path_or_text.lstrip().startswith('<'):
        text, source = path_or_text, 'URDF text'
    else:
        path = Path(path_or_text)
        source = str(path)
        try:
            text = path.read_bytes()
        except OSError as error:
            raise ConfigurationError(f'cannot read URDF {path}: {error.strerror}') from None
    return robot_element(text, source), source


def robot_element(text, source: str) -> ET.Element:
    """The <robot> element of URDF ``text`` (str or bytes); ConfigurationError naming ``source`` and the fault
    when it is not well-formed XML or its root is another element."""
    try:
        root = ET.fromstring(text)
    except ET.ParseError as error:
        raise ConfigurationError(f'{source} is not well-formed XML: {error}') from None
    if root.tag != 'robot':
        raise ConfigurationError(f'{source}: the root element must be <robot>, got <{root.tag}>')
    return root


class _Joint:
    def __init__(self, element, source):
        self.name = element.get('name')
        self.type = element.get('type')
        parent, child = element.find('parent'), element.find('child')
        if not self.name or parent is None or child is None or not parent.get('link') or not child.get('link'):
            raise ConfigurationError(f'{source}: every <joint> needs a name, <parent link=...> and <child link=...>')
        self.parent, self.child = parent.get('link'), child.get('link')
        self.xyz, self.rpy = _origin(element.find('origin'), f'{source}: joint {self.name}')
        axis = element.find('axis')
        self.axis = _floats(axis.get('xyz') if axis is not None else None, (1.0, 0.0, 0.0),
                            f'{source}: joint {self.name} axis')  # URDF's default axis is x

    def transform(self) -> np.ndarray:
        matrix = np.eye(4)
        matrix[:3, :3] = rpy_matrix(*self.rpy)
        matrix[:3, 3] = self.xyz
        return matrix


def _floats(text, default, where):
    if text is None:
        return np.array(default, dtype=float)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise ConfigurationError(f'{where}: expected 3 numbers, got {text!r}') from None
    if values.shape != (3,) or not np.all(np.isfinite(values)):
        raise ConfigurationError(f'{where}: expected 3 finite numbers, got {text!r}')
    return values


def _origin(element, where):
    if element is None:
        return np.zeros(3), np.zeros(3)
    return (_floats(element.get('xyz'), (0.0, 0.0, 0.0), f'{where} origin xyz'),
            _floats(element.get('rpy'), (0.0, 0.0, 0.0), f'{where} origin rpy'))


def _number(element, attribute, where):
    try:
        value = float(element.get(attribute, '0'))
    except ValueError:
        raise ConfigurationError(f'{where}: {attribute} must be a number, got {element.get(attribute)!r}') from None
    if not math.isfinite(value):
        raise ConfigurationError(f'{where}: {attribute} must be finite, got {value!r}')
    return value


class _Urdf:
    """Links and joints of one <robot>, with the few queries the 2R reader needs."""

    def __init__(self, root, source):
        self.source = source
        self.links = {}
        for element in root.findall('link'):
            name = element.get('name')
            if not name:
                raise ConfigurationError(f'{source}: a <link> has no name')
            if name in self.links:
                raise ConfigurationError(f'{source}: link {name!r} is defined twice')
            self.links[name] = element
        self.joints = {}
        self.parent_joint = {}
        for element in root.findall('joint'):
            joint = _Joint(element, source)
            if joint.name in self.joints:
                raise ConfigurationError(f'{source}: joint {joint.name!r} is defined twice')
            for link in (joint.parent, joint.child):
                if link not in self.links:
                    raise ConfigurationError(f'{source}: joint {joint.name!r} refers to the undefined link {link!r}')
            if joint.child in self.parent_joint:
                raise ConfigurationError(f'{source}: link {joint.child!r} has two parent joints '
                                         f'({self.parent_joint[joint.child].name!r}, {joint.name!r})')
            self.joints[joint.name] = joint
            self.parent_joint[joint.child] = joint

    def joint(self, name) -> _Joint:
        if name not in self.joints:
            raise ConfigurationError(f"{self.source}: no joint named {name!r}; joints: "
                                     f"{', '.join(sorted(self.joints)) or 'none'}")
        return self.joints[name]

    def check_revolute_about_z(self, joint: _Joint) -> None:
        if joint.type not in ('revolute', 'continuous'):
            raise ConfigurationError(f'{self.source}: joint {joint.name!r} must be revolute or continuous for a 2R '
                                     f'arm, got type {joint.type!r}')
        norm = np.linalg.norm(joint.axis)
        if norm == 0.0 or np.abs(joint.axis / norm - (0.0, 0.0, 1.0)).max() > TOLERANCE:
            raise ConfigurationError(
                f'{self.source}: joint {joint.name!r} must turn about its own +z axis (<axis xyz="0 0 1"/>; -z '
                f'would mirror the angle), got axis {joint.axis.tolist()}. Rotate the frames instead')

    def fixed_transform(self, ancestor: str, link: str) -> np.ndarray:
        """Pose of ``link`` in ``ancestor``'s frame, through fixed joints only."""
        if link not in self.links:
            raise ConfigurationError(f"{self.source}: no link named {link!r} (the tool); links: "
                                     f"{', '.join(sorted(self.links))}")
        transform = np.eye(4)
        current = link
        while current != ancestor:
            joint = self.parent_joint.get(current)
            if joint is None:
                raise ConfigurationError(f'{self.source}: link {link!r} is not below link {ancestor!r}')
            if joint.type != 'fixed':
                raise ConfigurationError(f'{self.source}: link {link!r} must be fixed to link {ancestor!r}, but '
                                         f'joint {joint.name!r} between them is {joint.type}')
            transform = joint.transform() @ transform
            current = joint.parent
        return transform

    def _children(self, link):
        return [joint for joint in self.joints.values() if joint.parent == link]

    def check_no_moving_joint_below(self, link: str, allowed: str | None = None) -> None:
        """Refuse a moving joint (other than ``allowed``) in the subtree fixed to ``link``."""
        for joint in self._children(link):
            if joint.name == allowed:
                continue
            if joint.type != 'fixed':
                raise ConfigurationError(f'{self.source}: not a 2R arm: joint {joint.name!r} ({joint.type}) moves '
                                         f'below link {link!r}')
            self.check_no_moving_joint_below(joint.child)

    def lumped_inertial(self, link: str):
        """(mass, centre of mass [x, y, z] in ``link``'s frame, izz about the centre of mass) of ``link`` and the
        links fixed to it."""
        parts = []  # (mass, position, rotated inertia tensor) in link's frame

        def collect(name, transform):
            inertial = self.links[name].find('inertial')
            if inertial is not None:
                where = f'{self.source}: link {name!r} inertial'
                mass_element, inertia_element = inertial.find('mass'), inertial.find('inertia')
                mass = _number(mass_element, 'value', f'{where} <mass>') if mass_element is not None else 0.0
                if mass < 0.0:
                    raise ConfigurationError(f'{where}: mass must be >= 0, got {mass}')
                tensor = np.zeros((3, 3))
                if inertia_element is not None:
                    values = {key: _number(inertia_element, key, f'{where} <inertia>')
                              for key in ('ixx', 'ixy', 'ixz', 'iyy', 'iyz', 'izz')}
                    tensor = np.array([[values['ixx'], values['ixy'], values['ixz']],
                                       [values['ixy'], values['iyy'], values['iyz']],
                                       [values['ixz'], values['iyz'], values['izz']]])
                xyz, rpy = _origin(inertial.find('origin'), where)
                rotation = transform[:3, :3] @ rpy_matrix(*rpy)
                parts.append((mass, transform[:3, :3] @ xyz + transform[:3, 3], rotation @ tensor @ rotation.T))
            for joint in self._children(name):
                if joint.type == 'fixed':
                    collect(joint.child, transform @ joint.transform())

        collect(link, np.eye(4))
        mass = sum(part[0] for part in parts)
        if mass <= 0.0:
            raise ConfigurationError(f'{self.source}: link {link!r} has no mass: give it an <inertial> with '
                                     '<mass value="..."/> and <inertia .../>')
        com = sum(part[0] * part[1] for part in parts) / mass
        izz = sum(part[2][2, 2] + part[0] * float((part[1][0] - com[0]) ** 2 + (part[1][1] - com[1]) ** 2)
                  for part in parts)
        return float(mass), com, float(izz)
