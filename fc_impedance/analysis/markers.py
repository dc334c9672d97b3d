"""The RViz scene of a run as plain data (no ROS): wall, reference path, end-effector trace and force arrows.

``MarkerScene`` takes what the topics bring (joint positions, reference samples, contact wrench, estimated wrench,
each with its stamp in seconds) and ``markers()`` returns ``MarkerData`` records in the world frame of
``two_link_arm.urdf``; the visualizer node (fc_impedance.nodes.visualizer_node) turns them into
visualization_msgs/Marker one to one. Every call returns the whole scene, so a late RViz gets all of it at the next
publication.

Coordinates. The core works in the paper's plane (x towards the wall, y up); the URDF's world has the plane point
(x, y) at world (x, 0, y) (``fc_impedance.core.urdf_model.plane_to_world``: base_link at the world origin, turned
+90 degrees about world x). The markers assume that placement, which is the package's URDF.

- wall (CUBE): the plane x = ``wall_position_x``, a slab ``WALL_THICKNESS`` thick behind the contact surface,
  spanning ``wall_span_y`` in the plane's y and ``WALL_WIDTH`` across it (world y), as the URDF's wall link.
- reference (LINE_STRIP, id 0): the reference samples received, one every ``sample_period_s`` of stamp time, the
  latest ``reference_length`` of them (with the defaults, one 10 s lap of the paper's circle); and the current x_d
  (SPHERE, id 1). Taken from /reference rather than from the trajectory's parameters, so it is whatever the
  trajectory node really sends.
- trace (LINE_STRIP): the end effector (forward kinematics of the arm model) every ``sample_period_s`` of stamp
  time, the latest ``trace_length`` points.
- contact_force, estimated_force (ARROW): from the end effector along the force the arm exerts on the wall,
  ``force_scale`` metres per newton; deleted while there is no force or it is older than ``STALE_AFTER_S`` against
  the latest joint state.

A stamp that goes back (the simulator was reset) clears the trace or the reference path.
"""

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from fc_impedance.core.arm import TwoLinkArm
from fc_impedance.core.errors import ConfigurationError
from fc_impedance.core.urdf_model import PLANE_TO_WORLD

CUBE, SPHERE, LINE_STRIP, ARROW = 'cube', 'sphere', 'line_strip', 'arrow'
ADD, DELETE, DELETE_ALL = 'add', 'delete', 'delete_all'

WALL_NS, REFERENCE_NS, TRACE_NS = 'wall', 'reference', 'trace'
CONTACT_FORCE_NS, ESTIMATED_FORCE_NS = 'contact_force', 'estimated_force'

#: RGBA. The wall as the URDF's wall_blue; the two force arrows in clearly different colours.
WALL_COLOR = (0.3, 0.45, 0.8, 0.6)
REFERENCE_COLOR = (0.2, 0.8, 0.2, 1.0)
TRACE_COLOR = (1.0, 0.85, 0.1, 1.0)
CONTACT_FORCE_COLOR = (0.9, 0.1, 0.1, 1.0)
ESTIMATED_FORCE_COLOR = (0.1, 0.8, 0.9, 1.0)

WALL_THICKNESS = 0.02  # m, behind the contact surface (URDF: box 0.02 x 0.3 x 0.6)
WALL_WIDTH = 0.3       # m, along world y (across the plane of motion)
LINE_WIDTH = 0.006     # m, LINE_STRIP scale.x
TARGET_DIAMETER = 0.025
ARROW_SHAFT = 0.012    # m, ARROW scale.x (shaft diameter)
ARROW_HEAD = 0.025     # m, ARROW scale.y (head diameter); scale.z (head length) 0: RViz's default
#: Arrows shorter than this (m) are not drawn (no contact).
MIN_ARROW_LENGTH = 1e-4
#: Stamps closer than this (s) count as equal when sampling (t_k = k T is not exact in floating point).
TIME_TOLERANCE_S = 1e-9
#: A force this much older (stamp s) than the latest joint state is no longer drawn.
STALE_AFTER_S = 0.5


@dataclass(frozen=True)
class MarkerSettings:
    """What the visualizer's parameters set (defaults: the paper's scene)."""

    force_scale: float = 0.002        # m/N: 140 N is a 0.28 m arrow
    sample_period_s: float = 0.02     # stamp time between two points of the trace and of the reference path
    trace_length: int = 500           # points: 10 s (the paper's run) at the default sample period
    reference_length: int = 500       # points: one 10 s lap at the default sample period
    wall_position_x: float = 0.95     # m, the wall is the plane x = wall_position_x
    wall_span_y: tuple = (0.7, 1.3)   # m, the wall's extent along the plane's y

    def __post_init__(self):
        for name in ('force_scale', 'sample_period_s', 'wall_position_x'):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigurationError(f'marker setting {name} must be a finite number, got {value!r}')
        if self.force_scale < 0.0 or self.sample_period_s < 0.0:
            raise ConfigurationError('force_scale and sample_period_s must be >= 0, got '
                                     f'{self.force_scale!r}, {self.sample_period_s!r}')
        for name in ('trace_length', 'reference_length'):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 2:
                raise ConfigurationError(f'marker setting {name} must be an integer >= 2, got {getattr(self, name)!r}')
        span = tuple(float(v) for v in self.wall_span_y)
        if len(span) != 2 or not all(math.isfinite(v) for v in span) or not span[0] < span[1]:
            raise ConfigurationError(f'wall_span_y must be [low, high] with low < high (m), got {self.wall_span_y!r}')
        object.__setattr__(self, 'wall_span_y', span)


@dataclass(frozen=True)
class MarkerData:
    """One marker, ROS-free: world coordinates (m), identity orientation, colour RGBA in [0, 1].

    ``scale`` means what visualization_msgs/Marker says for the kind: CUBE and SPHERE sizes, LINE_STRIP scale.x the
    line width, ARROW (given by two points) shaft diameter, head diameter, head length.
    """

    namespace: str
    marker_id: int
    kind: str
    action: str = ADD
    position: tuple = (0.0, 0.0, 0.0)
    scale: tuple = (1.0, 1.0, 1.0)
    color: tuple = (1.0, 1.0, 1.0, 1.0)
    points: tuple = ()


def to_world(plane_points) -> tuple:
    """World (x, y, z) tuples of plane points (x, y): (x, 0, y)."""
    points = np.asarray(plane_points, dtype=float).reshape(-1, 2)
    return tuple(map(tuple, (points @ PLANE_TO_WORLD.T).tolist()))


def wall_marker(settings: MarkerSettings) -> MarkerData:
    """The wall slab: its face is the plane x = wall_position_x, its body behind it (larger x)."""
    low, high = settings.wall_span_y
    centre = to_world([(settings.wall_position_x + WALL_THICKNESS / 2.0, (low + high) / 2.0)])[0]
    return MarkerData(WALL_NS, 0, CUBE, position=centre, scale=(WALL_THICKNESS, WALL_WIDTH, high - low),
                      color=WALL_COLOR)


def line_strip(namespace: str, marker_id: int, plane_points, color) -> MarkerData:
    """A LINE_STRIP through the plane points; DELETE while there are fewer than two (nothing to draw)."""
    if len(plane_points) < 2:
        return MarkerData(namespace, marker_id, LINE_STRIP, DELETE)
    return MarkerData(namespace, marker_id, LINE_STRIP, scale=(LINE_WIDTH, 0.0, 0.0), color=color,
                      points=to_world(plane_points))


def force_arrow(namespace: str, origin, force, scale: float, color) -> MarkerData:
    """An ARROW from the plane point ``origin`` to origin + scale * force; DELETE if shorter than
    MIN_ARROW_LENGTH or if origin or force is unknown (None)."""
    if origin is None or force is None:
        return MarkerData(namespace, 0, ARROW, DELETE)
    tip = (origin[0] + scale * force[0], origin[1] + scale * force[1])
    if math.hypot(tip[0] - origin[0], tip[1] - origin[1]) < MIN_ARROW_LENGTH:
        return MarkerData(namespace, 0, ARROW, DELETE)
    return MarkerData(namespace, 0, ARROW, scale=(ARROW_SHAFT, ARROW_HEAD, 0.0), color=color,
                      points=to_world([origin, tip]))


class _Samples:
    """Plane points taken every ``period`` of stamp time, the latest ``length`` of them."""

    def __init__(self, period: float, length: int):
        self.period = period
        self.points = deque(maxlen=length)
        self.last_t = None

    def due(self, t: float) -> bool:
        """A point stamped ``t`` would be kept (the first, one a period after the last, or a new episode)."""
        last = self.last_t
        return last is None or t < last or t - last >= self.period - TIME_TOLERANCE_S

    def add(self, t: float, point) -> None:
        if self.last_t is not None and t < self.last_t:
            self.points.clear()  # the stamps went back: a new episode
            self.last_t = None
        if self.due(t):
            self.points.append((float(point[0]), float(point[1])))
            self.last_t = t


class MarkerScene:
    """The latest state of the scene, fed from the topics; ``markers()`` is what to publish."""

    def __init__(self, arm: TwoLinkArm, settings: MarkerSettings = MarkerSettings()):
        self.arm = arm
        self.settings = settings
        self._trace = _Samples(settings.sample_period_s, settings.trace_length)
        self._reference = _Samples(settings.sample_period_s, settings.reference_length)
        self._end_effector = None   # plane point of the latest joint state
        self._state_t = None
        self._target = None         # latest x_d
        self._forces = {CONTACT_FORCE_NS: None, ESTIMATED_FORCE_NS: None}  # ns -> (t, fx, fy)
        self._first = True
        #: Counts the inputs and setting changes: the scene is unchanged while it stays the same.
        self.version = 0

    def update_settings(self, settings: MarkerSettings) -> None:
        """Settings that apply from the next markers() on (force_scale, wall); the buffers' sizes stay."""
        self.settings = settings
        self.version += 1

    def trace_due(self, t: float) -> bool:
        """A joint state stamped ``t`` adds a point to the trace (a caller may skip decoding the others until it
        needs the latest one)."""
        return self._trace.due(t)

    def reference_due(self, t: float) -> bool:
        """A reference sample stamped ``t`` adds a point to the reference path."""
        return self._reference.due(t)

    def add_joint_positions(self, t: float, q1: float, q2: float) -> None:
        x, y = self.arm.kinematics_scalars(q1, q2, 0.0, 0.0)[:2]
        self._end_effector = (x, y)
        self._state_t = t
        self._trace.add(t, (x, y))
        self.version += 1

    def add_reference(self, t: float, x: float, y: float) -> None:
        self._target = (x, y)
        self._reference.add(t, (x, y))
        self.version += 1

    def set_contact_force(self, t: float, fx: float, fy: float) -> None:
        """The force the arm exerts on the wall (plane components, N), measured (/wall/wrench)."""
        self._forces[CONTACT_FORCE_NS] = (t, fx, fy)
        self.version += 1

    def set_estimated_force(self, t: float, fx: float, fy: float) -> None:
        """The controller's estimate of that force (plane components, N)."""
        self._forces[ESTIMATED_FORCE_NS] = (t, fx, fy)
        self.version += 1

    @property
    def end_effector(self):
        """Plane position of the end effector at the latest joint state (None before any)."""
        return self._end_effector

    @property
    def trace(self) -> list:
        return list(self._trace.points)

    @property
    def reference_path(self) -> list:
        return list(self._reference.points)

    def _fresh_force(self, namespace):
        sample = self._forces[namespace]
        if sample is None or self._state_t is None or self._state_t - sample[0] > STALE_AFTER_S:
            return None
        return sample[1], sample[2]

    def markers(self) -> list:
        """The whole scene. The first call starts with DELETE_ALL, which clears what an earlier run left in RViz."""
        settings = self.settings
        markers = []
        if self._first:
            markers.append(MarkerData('', 0, CUBE, DELETE_ALL))
            self._first = False
        markers.append(wall_marker(settings))
        markers.append(line_strip(REFERENCE_NS, 0, self._reference.points, REFERENCE_COLOR))
        if self._target is None:
            markers.append(MarkerData(REFERENCE_NS, 1, SPHERE, DELETE))
        else:
            markers.append(MarkerData(REFERENCE_NS, 1, SPHERE, position=to_world([self._target])[0],
                                      scale=(TARGET_DIAMETER,) * 3, color=REFERENCE_COLOR))
        markers.append(line_strip(TRACE_NS, 0, self._trace.points, TRACE_COLOR))
        for namespace, color in ((CONTACT_FORCE_NS, CONTACT_FORCE_COLOR), (ESTIMATED_FORCE_NS, ESTIMATED_FORCE_COLOR)):
            markers.append(force_arrow(namespace, self._end_effector, self._fresh_force(namespace),
                                       settings.force_scale, color))
        return markers
