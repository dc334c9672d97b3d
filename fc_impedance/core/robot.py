"""Any serial arm from its URDF, through Pinocchio: joint-space dynamics and the tool frame's kinematics.

``RobotModel`` is built from URDF *text* (the ``robot_description`` string, as ros2_control receives it) and the
names of the joints it commands, in the order of the effort command. It gives, at a state (q, q'):

- D(q) (mass matrix), C(q, q') q' + g(q) (nonlinear effects), g(q);
- the tool frame's pose in the base frame, its Jacobian J(q) (6 × n: linear rows, then angular, in base-frame axes,
  of the tool frame's origin) and J'(q, q') q' (the classical acceleration of that origin at q'' = 0);
- the joint limits of the URDF.

Movable joints the controller does not command (the Panda's fingers) are locked at configured positions
(``pinocchio.buildReducedModel``), so the URDF is used as it is. The base frame must be fixed to the URDF's root
(no moving joint above it): task coordinates are expressed in it, and gravity (along the root's -z, as in ROS) is
rotated into it — the paper's ``two_link_arm.urdf`` turns base_link so that gravity is along its -y.

It implements the model interface of ``fc_impedance.core.model``, as the paper's closed-form arm
(``fc_impedance.core.arm.TwoLinkArm``) does; test/test_robot.py checks that this model equals that one to 1e-10 on
``urdf/two_link_arm.urdf``.
"""

from pathlib import Path

import numpy as np
import pinocchio as pin

from fc_impedance.core.errors import ConfigurationError, ShapeError
from fc_impedance.core.model import RobotState

#: Joint types that Pinocchio reads as one degree of freedom (revolute, prismatic; continuous becomes RUBZ etc.).
_ONE_DOF = 1


class RobotModel:
    """A serial arm from its URDF; ``state(q, dq)`` evaluates it (one Pinocchio pass), nothing else is cached."""

    def __init__(self, urdf_text: str, joints, base_frame: str, tool_frame: str, locked_positions=None,
                 gravity: float = 9.81, source: str = 'robot_description'):
        """``joints``: commanded joint names, the order of q, q' and the torque. ``locked_positions``: {name: value}
        for movable joints not commanded (default 0 for any not listed). ``source`` names the URDF in messages."""
        if not isinstance(urdf_text, str) or not urdf_text.strip():
            raise ConfigurationError(f'{source} is empty: give the URDF text (or a robot_description_file)')
        try:
            full = pin.buildModelFromXML(urdf_text)
        except Exception as error:  # Pinocchio raises RuntimeError/ValueError with the parser's text
            first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            raise ConfigurationError(f'{source} is not a URDF Pinocchio can read: {first}') from None
        joints = [str(name) for name in joints]
        if not joints:
            raise ConfigurationError('joints is empty: name the commanded joints, in the order of the effort command')
        if len(set(joints)) != len(joints):
            raise ConfigurationError(f'joints names a joint twice: {joints}')
        movable = [name for name in full.names[1:]]
        for name in joints:
            if name not in movable:
                raise ConfigurationError(f'joint {name!r} is not a movable joint of {source}; movable joints: '
                                         f"{', '.join(movable) or '(none)'}")
            joint = full.joints[full.getJointId(name)]
            if joint.nv != _ONE_DOF or joint.nq != _ONE_DOF:
                raise ConfigurationError(f'joint {name!r} is a {joint.shortname()} joint; only revolute and prismatic '
                                         'joints (with limits) can be commanded')
        locked_positions = dict(locked_positions or {})
        unknown = sorted(set(locked_positions) - set(movable))
        if unknown:
            raise ConfigurationError(f"locked joint(s) {', '.join(unknown)} not movable joints of {source}")
        both = sorted(set(locked_positions) & set(joints))
        if both:
            raise ConfigurationError(f"joint(s) {', '.join(both)} are both commanded and locked")
        reference_q = pin.neutral(full)
        locked_ids = []
        for name in movable:
            if name in joints:
                continue
            joint_id = full.getJointId(name)
            if full.joints[joint_id].nq != 1:
                raise ConfigurationError(f'joint {name!r} is not commanded and cannot be locked at a position '
                                         '(only 1-DoF joints can)')
            reference_q[full.joints[joint_id].idx_q] = float(locked_positions.get(name, 0.0))
            locked_ids.append(joint_id)
        model = pin.buildReducedModel(full, locked_ids, reference_q) if locked_ids else full
        # Reorder: Pinocchio's q follows the tree; ours follows ``joints``.
        tree_order = [model.getJointId(name) for name in joints]
        self._index = np.array([model.joints[j].idx_v for j in tree_order])
        if sorted(self._index.tolist()) != list(range(model.nv)):
            raise ConfigurationError(f'{source}: the commanded joints {joints} must be all the movable joints left '
                                     'after locking the others')
        self._lower = np.tril_indices(model.nv, -1)
        self._identity_order = bool(np.all(self._index == np.arange(model.nv)))
        for frame_name, role in ((base_frame, 'base_frame'), (tool_frame, 'tool_frame')):
            if not model.existFrame(frame_name):
                frames = sorted({frame.name for frame in model.frames if frame.name != 'universe'})
                raise ConfigurationError(f'{role} {frame_name!r} is not a frame of {source}; frames: '
                                         f"{', '.join(frames)}")
        self._base_id = model.getFrameId(base_frame)
        self._tool_id = model.getFrameId(tool_frame)
        if model.frames[self._base_id].parentJoint != 0:
            raise ConfigurationError(f'base_frame {base_frame!r} moves with joint '
                                     f"{model.names[model.frames[self._base_id].parentJoint]!r}; the base frame must "
                                     "be fixed to the URDF's root")
        if model.frames[self._tool_id].parentJoint == 0:
            raise ConfigurationError(f'tool_frame {tool_frame!r} does not move with any commanded joint')
        if not (isinstance(gravity, (int, float)) and np.isfinite(gravity) and gravity >= 0.0):
            raise ConfigurationError(f'gravity must be a finite number >= 0, got {gravity!r}')
        model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
        self.model = model
        self.data = model.createData()
        self.joint_names = tuple(joints)
        self.dof = model.nv
        self.base_frame, self.tool_frame, self.source = base_frame, tool_frame, source
        self.gravity = float(gravity)
        self.locked_positions = {name: float(locked_positions.get(name, 0.0)) for name in movable
                                 if name not in joints}
        data = self.data
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        base = data.oMf[self._base_id]
        #: Rotation world -> base (R^T of the base pose) and the base origin in the world: constant.
        self._world_to_base = base.rotation.T.copy()
        self._base_origin = base.translation.copy()
        self._rotate6 = np.kron(np.eye(2), self._world_to_base)
        #: The base frame is the root's frame: no transform on the hot path.
        self._base_is_root = bool(np.allclose(self._world_to_base, np.eye(3), rtol=0.0, atol=1e-15)
                                  and not np.any(self._base_origin))
        #: Limits of the URDF, in ``joints`` order (inf where the URDF gives none).
        self.lower_limits = self._ordered(model.lowerPositionLimit)
        self.upper_limits = self._ordered(model.upperPositionLimit)
        self.velocity_limits = self._ordered(model.velocityLimit)
        self.effort_limits = self._ordered(model.effortLimit)

    # ---- order conversion ------------------------------------------------------------------------------------
    def _ordered(self, tree_vector) -> np.ndarray:
        """A Pinocchio (tree-order) vector in ``joints`` order."""
        return np.array(tree_vector, dtype=float)[self._index]

    def _tree(self, vector) -> np.ndarray:
        """A ``joints``-order vector in Pinocchio's tree order."""
        if self._identity_order:
            return np.asarray(vector, dtype=float)
        out = np.empty(self.dof)
        out[self._index] = vector
        return out

    def _check(self, vector, name) -> np.ndarray:
        array = np.asarray(vector, dtype=float)
        if array.shape != (self.dof,):
            raise ShapeError(f'{name} must have {self.dof} values (joints {list(self.joint_names)}), got shape '
                             f'{array.shape}')
        return array

    # ---- evaluation ------------------------------------------------------------------------------------------
    def state(self, q, dq, dynamics: bool = True) -> RobotState:
        """Kinematics of the tool frame (and with ``dynamics`` D and C q' + g) at (q, q'), in ``joints`` order."""
        model, data = self.model, self.data
        q_tree, v_tree = self._tree(self._check(q, 'q')), self._tree(self._check(dq, 'dq'))
        if dynamics:
            pin.computeAllTerms(model, data, q_tree, v_tree)  # M, nle, J, dJ in one pass
        else:
            pin.computeJointJacobiansTimeVariation(model, data, q_tree, v_tree)  # also the placements and J
        tool = pin.updateFramePlacement(model, data, self._tool_id)  # data.oMf[...] would copy every frame
        jacobian = pin.getFrameJacobian(model, data, self._tool_id, pin.LOCAL_WORLD_ALIGNED)
        jacobian_dot = pin.getFrameJacobianTimeVariation(model, data, self._tool_id, pin.LOCAL_WORLD_ALIGNED)
        # Classical acceleration of the origin at q'' = 0: dJ q' (linear rows hold it with LOCAL_WORLD_ALIGNED).
        jdq = jacobian_dot @ v_tree
        if self._base_is_root:
            jac, position, rotation = jacobian, tool.translation, tool.rotation
        else:
            jdq, jac = self._rotate6 @ jdq, self._rotate6 @ jacobian
            position = self._world_to_base @ (tool.translation - self._base_origin)
            rotation = self._world_to_base @ tool.rotation
        if not self._identity_order:
            jac = jac[:, self._index]
        if not dynamics:
            return RobotState(position, rotation, jac, jdq)
        mass = np.array(data.M)  # Pinocchio fills the upper triangle only
        mass[self._lower] = mass.T[self._lower]
        nle = np.array(data.nle)
        if not self._identity_order:
            mass = mass[np.ix_(self._index, self._index)]
            nle = nle[self._index]
        return RobotState(position, rotation, jac, jdq, mass, nle)

    def control_terms(self, q, dq):
        """The hot path of the model-based laws, one Pinocchio pass and no copies it can avoid:
        (position, rotation, J (6 × n), J' q' (6), D^-1 (n × n, from Pinocchio's sparse Cholesky), C q' + g),
        in ``joints`` order. D itself is not formed: the laws need only its inverse."""
        model, data = self.model, self.data
        identity = self._identity_order
        q_tree = q if identity else self._tree(q)
        v_tree = dq if identity else self._tree(dq)
        pin.computeAllTerms(model, data, q_tree, v_tree)
        tool = pin.updateFramePlacement(model, data, self._tool_id)
        jacobian = pin.getFrameJacobian(model, data, self._tool_id, pin.LOCAL_WORLD_ALIGNED)
        jdq = pin.getFrameJacobianTimeVariation(model, data, self._tool_id, pin.LOCAL_WORLD_ALIGNED) @ v_tree
        pin.cholesky.decompose(model, data)
        mass_inverse = pin.cholesky.computeMinv(model, data)
        nle = data.nle
        if self._base_is_root:
            position, rotation = tool.translation, tool.rotation
        else:
            jdq, jacobian = self._rotate6 @ jdq, self._rotate6 @ jacobian
            position = self._world_to_base @ (tool.translation - self._base_origin)
            rotation = self._world_to_base @ tool.rotation
        if not identity:
            index = self._index
            jacobian, nle = jacobian[:, index], nle[index]
            mass_inverse = mass_inverse[np.ix_(index, index)]
        return position, rotation, jacobian, jdq, mass_inverse, nle.copy()

    def gravity_torque(self, q) -> np.ndarray:
        """g(q) (N m): the torque that holds the arm still against gravity."""
        return self._ordered(pin.computeGeneralizedGravity(self.model, self.data, self._tree(self._check(q, 'q'))))

    def forward_dynamics(self, q, dq, tau) -> np.ndarray:
        """q'' (ABA) for torque ``tau`` without external forces."""
        q_tree, v_tree = self._tree(self._check(q, 'q')), self._tree(self._check(dq, 'dq'))
        return self._ordered(pin.aba(self.model, self.data, q_tree, v_tree, self._tree(self._check(tau, 'tau'))))

    def tool_pose(self, q):
        """(position, rotation) of the tool frame in the base frame at q."""
        pin.framesForwardKinematics(self.model, self.data, self._tree(self._check(q, 'q')))
        tool = self.data.oMf[self._tool_id]
        return self._world_to_base @ (tool.translation - self._base_origin), self._world_to_base @ tool.rotation

    def contact_mass_bound(self):
        """None: no bound on the apparent mass over the workspace is known for a general arm (the controller's
        sampled-stability check then takes the target inertia)."""
        return None

    def tool_positions(self, q_rows) -> np.ndarray:
        """The tool origin (N × 3, base frame) at each row of joint positions."""
        return np.array([self.tool_pose(q)[0] for q in np.asarray(q_rows, dtype=float)])

    def base_to_world(self):
        """(R, p) of the base frame in the URDF's root frame (constant)."""
        return self._world_to_base.T.copy(), self._base_origin.copy()


# ---- where URDFs come from ---------------------------------------------------------------------------------------
#: Source-tree root of this package (config/, urdf/ beside fc_impedance/).
_SOURCE_ROOT = Path(__file__).resolve().parents[2]


def package_share(package: str) -> Path:
    """The folder ``package://<package>/`` names: this package's own source/share tree, ament's share folders, or
    an installed Python distribution that ships the package's data (example-robot-data: its cmeel prefix)."""
    if package == 'fc_impedance' and (_SOURCE_ROOT / 'urdf').is_dir():
        return _SOURCE_ROOT
    import os
    import sys
    # ament's share folders (a colcon install or a ROS distribution), read from the environment: no ROS import here.
    candidates = [Path(prefix) / 'share' / package
                  for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if prefix]
    for prefix in {sys.prefix, sys.base_prefix}:
        candidates.append(Path(prefix) / 'lib' / f'python{sys.version_info.major}.{sys.version_info.minor}'
                          / 'site-packages' / 'cmeel.prefix' / 'share' / package)
        candidates.append(Path(prefix) / 'share' / package)
    for candidate in candidates:
        if candidate.is_dir():
            return candidate
    raise ConfigurationError(f'package {package!r} not found (looked in {", ".join(str(c) for c in candidates)})'
                             + ('; pip install example-robot-data' if package == 'example-robot-data' else ''))


def resolve_description_file(name: str, relative_to: Path | None = None) -> Path:
    """A URDF path: ``package://pkg/rel/path``, an absolute path, or a path relative to ``relative_to`` (a scenario
    file's folder) or to this package's source root."""
    if name.startswith('package://'):
        package, _, rest = name[len('package://'):].partition('/')
        path = package_share(package) / rest
    else:
        path = Path(name)
        if not path.is_absolute():
            options = [base / path for base in (relative_to, _SOURCE_ROOT) if base is not None]
            path = next((option for option in options if option.is_file()), options[0] if options else path)
    if not path.is_file():
        raise ConfigurationError(f'robot description file {name!r} not found ({path})')
    return path


def read_description(description: str = '', description_file: str = '', relative_to: Path | None = None):
    """(URDF text, source name) from a ``robot_description`` string or a file; the string wins when both are given."""
    if description.strip():
        return description, 'robot_description'
    path = resolve_description_file(description_file, relative_to)
    try:
        return path.read_text(), str(path)
    except (OSError, UnicodeDecodeError) as error:
        raise ConfigurationError(f'cannot read robot description file {path}: {error}') from None
