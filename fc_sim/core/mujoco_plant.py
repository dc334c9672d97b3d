"""MuJoCo as the plant engine: the same URDF the controller reads, integrated by physics its authors did not write.

The model is compiled from the URDF text (geometry dropped, uncommanded joints frozen: ``fc_sim.core.urdf_text``),
with the URDF's inertias as given (no balancing, none from geometry). To it are added a small sphere at the tool's
contact point, the wall as a plane and one contact pair between the two (nothing else collides), and per commanded
joint an armature, viscous damping and Coulomb friction (``frictionloss``), zero by default so that the plant stays
the controller's model. The URDF's joint limits are not enforced (the builtin plant does not enforce them either)
and its ``<dynamics>`` are replaced by the values given here.

The contact is a linear spring-damper of the wall's own numbers. MuJoCo's soft contact force is
f = (k·pen − b·v − d·a0) / (d·A + (1 − d)·Ã) for solref = (−k, −b) (direct stiffness and damping, which MuJoCo
divides by dmax² and dmax), impedance d, the contact's exact inverse mass A, its constant approximation Ã
(``body_invweight0``) and the unconstrained acceleration a0. With d at its floor (solimp 1e-4 1e-4) this is
f ≈ (k·pen − b·v) / Ã, so solref = (−K·Ã, −D·Ã) realises the wall's K and D (test_mujoco_plant.py measures it to
within 1 %). The plane is moved into the wall by the sphere's radius, so that MuJoCo's penetration is the depth of
the sphere's centre, the contact point: the force starts at zero penetration, no margin needed.

Friction (the wall's ``friction`` > 0) uses condim 3 with an elliptic cone. The friction rows share the normal
row's tiny impedance, which would leave them without effect; ``impratio`` = 1/d (MuJoCo's ratio of frictional to
normal impedance) restores an impedance near 1/2, and their reference acceleration -b v_t (``solreffriction``,
b = 1 / (4 h)) stops a tangential slip in about four steps. Sliding, the force is then at the Coulomb bound
mu f_n, against the slip (measured: the ratio is mu to 4 digits). Below the bound, friction is MuJoCo's regularised
one: the tool creeps slowly under a tangential load instead of sticking exactly.
"""

import math

import mujoco
import numpy as np

from fc_impedance.core.errors import ConfigurationError, DivergenceError
from fc_sim.core.contact import PlaneWall
from fc_sim.core.urdf_text import engine_urdf

#: The contact impedance (MuJoCo's d), at its floor: the normal force is then linear in the penetration.
CONTACT_IMPEDANCE = 1e-4
#: Radius (m) of the contact sphere; the plane is shifted by it, so it changes no force.
CONTACT_RADIUS = 0.001
#: Largest ω·h (the contact mode's angular frequency sqrt(K/m) times the MuJoCo step) accepted per integrator.
#: Measured (bench/bench_mujoco.py, the paper's arm thrown at the wall at 0.5 m/s, peak force against a 256-substep
#: run): RK4 is off by 0.05 % at ω·h = 0.54, 1.1-1.4 % at 1.1-1.2 and useless at 2.4; Euler and implicitfast (the
#: same here: no velocity-dependent forces) are off by 3.8 % at 0.54, 0.9-1.1 % at 0.27.
MAX_CONTACT_FREQUENCY_STEP = {'rk4': 1.0, 'euler': 0.25, 'implicitfast': 0.25}
INTEGRATORS = {'rk4': mujoco.mjtIntegrator.mjINT_RK4, 'implicitfast': mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
               'euler': mujoco.mjtIntegrator.mjINT_EULER}
_CONTACT_GEOM, _WALL_GEOM, _CONTACT_SITE = 'fc_contact_sphere', 'fc_wall_plane', 'fc_contact_point'
_INSTABILITY_WARNINGS = (int(mujoco.mjtWarning.mjWARN_BADQPOS), int(mujoco.mjtWarning.mjWARN_BADQVEL),
                         int(mujoco.mjtWarning.mjWARN_BADQACC))


def _per_joint(values, joint_names, what) -> np.ndarray:
    """A per-joint array from None (zeros), a number (all joints) or a {name: value} mapping / sequence."""
    n = len(joint_names)
    if values is None:
        return np.zeros(n)
    if isinstance(values, dict):
        unknown = sorted(set(values) - set(joint_names))
        if unknown:
            raise ConfigurationError(f'{what} names joints that are not commanded: {unknown}')
        values = [values.get(name, 0.0) for name in joint_names]
    try:
        array = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
    except (TypeError, ValueError):
        raise ConfigurationError(f'{what} needs one non-negative number per joint ({n}), got {values!r}') from None
    if not np.all(np.isfinite(array)) or np.any(array < 0.0):
        raise ConfigurationError(f'{what} must be finite and non-negative, got {array.tolist()}')
    return array


class MujocoPlant:
    """The true arm and the wall in MuJoCo, behind the ``fc_sim.core.engine.Plant`` interface.

    Positions and forces are in ``base_frame`` (a URDF link fixed to the world); gravity is along the world's -z.
    ``step(torque, dt)`` holds the torque for dt in ``substeps`` MuJoCo steps of dt/substeps (``control_period``
    fixes the timestep at construction, since the stiffness check needs it).
    """

    def __init__(self, urdf_text: str, joint_names, base_frame: str, tool_frame: str, contact_offset=(0.0, 0.0, 0.0),
                 wall: PlaneWall | None = None, locked_joints=None, armature=None, joint_damping=None,
                 joint_friction=None, control_period: float = 1e-3, substeps: int = 4, integrator: str = 'rk4',
                 gravity: float = 9.81, max_joint_speed: float = math.inf):
        self.joint_names = tuple(joint_names)
        self.wall = wall if wall is not None else PlaneWall()
        if not isinstance(self.wall, PlaneWall):
            raise ConfigurationError(f'wall must be a PlaneWall, got {type(self.wall).__name__}')
        if integrator not in INTEGRATORS:
            raise ConfigurationError(f'integrator must be one of {", ".join(INTEGRATORS)}, got {integrator!r}')
        if not (isinstance(substeps, int) and substeps >= 1):
            raise ConfigurationError(f'substeps must be a positive integer, got {substeps!r}')
        if not (isinstance(control_period, (int, float)) and math.isfinite(control_period) and control_period > 0):
            raise ConfigurationError(f'control_period must be a positive number of seconds, got {control_period!r}')
        if not (isinstance(gravity, (int, float)) and math.isfinite(gravity)):
            raise ConfigurationError(f'gravity must be a finite number (m/s^2), got {gravity!r}')
        if not (isinstance(max_joint_speed, (int, float)) and max_joint_speed > 0):
            raise ConfigurationError(f'max_joint_speed must be positive (rad/s), got {max_joint_speed!r}')
        offset = np.asarray(contact_offset, dtype=float)
        if offset.shape != (3,) or not np.all(np.isfinite(offset)):
            raise ConfigurationError(f'contact_offset must be 3 finite numbers (m, tool frame), got {contact_offset!r}')
        self.control_period = float(control_period)
        self.contact_offset = offset
        self.substeps = substeps
        self.integrator = integrator
        self.max_joint_speed = float(max_joint_speed)
        self.armature = _per_joint(armature, self.joint_names, 'armature')
        self.joint_damping = _per_joint(joint_damping, self.joint_names, 'joint_damping')
        self.joint_friction = _per_joint(joint_friction, self.joint_names, 'joint_friction')
        text, self.locked_joints = engine_urdf(urdf_text, self.joint_names, locked_joints)
        self.model = self._compile(text, base_frame, tool_frame, offset, gravity)
        self.data = mujoco.MjData(self.model)
        model = self.model
        joint_ids = [model.joint(name).id for name in self.joint_names]
        self._qpos_index = np.array([model.jnt_qposadr[j] for j in joint_ids])
        self._dof_index = np.array([model.jnt_dofadr[j] for j in joint_ids])
        self._contact_site = model.site(_CONTACT_SITE).id
        self._contact_body = model.geom(_CONTACT_GEOM).bodyid[0]
        self._wall_geom = model.geom(_WALL_GEOM).id
        data = self.data  # views into MuJoCo's memory, valid for the life of ``data``
        self._qpos, self._qvel, self._qfrc_applied = data.qpos, data.qvel, data.qfrc_applied
        self._warnings = data.warning.number
        self._saved_qpos, self._saved_qvel = data.qpos.copy(), data.qvel.copy()
        self._torque = np.zeros(model.nv)
        self._integrate = {'rk4': lambda m, d: mujoco.mj_RungeKutta(m, d, 4), 'euler': mujoco.mj_Euler,
                           'implicitfast': mujoco.mj_implicit}[integrator]
        mujoco.mj_forward(model, self.data)
        self._base_rotation = self.data.xmat[self._base_body].reshape(3, 3).copy()
        self._base_position = self.data.xpos[self._base_body].copy()
        # The wall's numbers through the contact's approximate inverse mass (see the module docstring).
        self.approximate_inverse_mass = float(model.body_invweight0[self._contact_body, 0])
        if not self.approximate_inverse_mass > 0.0:
            raise ConfigurationError(f'tool_frame {tool_frame!r} cannot move (no joint moves its link): no '
                                     'contact with the wall is possible')
        model.pair_solref[0] = (-self.wall.stiffness * self.approximate_inverse_mass,
                                -self.wall.damping * self.approximate_inverse_mass)
        self.time = 0.0
        self.reset(np.zeros(len(self.joint_names)), np.zeros(len(self.joint_names)))

    # --- construction -------------------------------------------------------------------------------------------
    def _compile(self, text, base_frame, tool_frame, offset, gravity):
        compiler_extension = ('<mujoco><compiler discardvisual="true" fusestatic="false" balanceinertia="false" '
                              'inertiafromgeom="false" autolimits="true"/></mujoco></robot>')
        text = text[:text.rindex('</robot>')] + compiler_extension
        try:
            spec = mujoco.MjSpec.from_string(text)
        except ValueError as error:
            raise ConfigurationError(f'MuJoCo cannot read the URDF: {str(error).strip().splitlines()[0]}') from None
        bodies = {body.name: body for body in spec.bodies}
        for role, name in (('base_frame', base_frame), ('tool_frame', tool_frame)):
            if name not in bodies:
                raise ConfigurationError(f'{role} {name!r} is not a link of the URDF (links: '
                                         f'{", ".join(sorted(n for n in bodies if n))})')
        for joint in spec.joints:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
            joint.damping = [0.0, 0.0, 0.0]  # MuJoCo 4.1: linear, then higher-order coefficients
            joint.stiffness = [0.0, 0.0, 0.0]
            joint.frictionloss = joint.armature = 0.0
        for name, armature, damping, friction in zip(self.joint_names, self.armature, self.joint_damping,
                                                     self.joint_friction, strict=True):
            joint = spec.joint(name)
            joint.armature, joint.frictionloss = float(armature), float(friction)
            joint.damping = [float(damping), 0.0, 0.0]
        tool = bodies[tool_frame]
        tool.add_site(name=_CONTACT_SITE, pos=offset, size=[CONTACT_RADIUS, 0, 0])
        tool.add_geom(name=_CONTACT_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[CONTACT_RADIUS, 0, 0], pos=offset,
                      contype=0, conaffinity=0, density=0.0, mass=0.0)
        # The plane is placed after a first compile, which gives the base frame's pose in the world.
        wall_geom = spec.worldbody.add_geom(name=_WALL_GEOM, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 1],
                                            contype=0, conaffinity=0)
        frictional = self.wall.friction > 0.0
        spec.add_pair(geomname1=_CONTACT_GEOM, geomname2=_WALL_GEOM, condim=3 if frictional else 1,
                      friction=[self.wall.friction, self.wall.friction, 0.0, 0.0, 0.0],
                      solimp=[CONTACT_IMPEDANCE, CONTACT_IMPEDANCE, 0.001, 0.5, 2.0], margin=0.0, gap=0.0)
        spec.option.timestep = self.control_period / self.substeps
        spec.option.integrator = INTEGRATORS[self.integrator]
        spec.option.gravity = [0.0, 0.0, -float(gravity)]
        if frictional:
            spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
            spec.option.impratio = 1.0 / CONTACT_IMPEDANCE
            # direct damping, which MuJoCo divides by dmax: b = 1 / (4 h) on the tangential slip
            spec.pairs[-1].solreffriction = [-1.0, -CONTACT_IMPEDANCE / (4.0 * spec.option.timestep)]
        try:
            model = spec.compile()
        except ValueError as error:
            raise ConfigurationError(f'MuJoCo cannot compile the URDF: {str(error).strip().splitlines()[0]}') from None
        self._base_body = model.body(base_frame).id
        if model.body_weldid[self._base_body] != 0:
            raise ConfigurationError(f'base_frame {base_frame!r} moves with the joints; it must be fixed to the world')
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        rotation = data.xmat[self._base_body].reshape(3, 3)
        normal_world = rotation @ np.asarray(self.wall.normal)
        point_world = data.xpos[self._base_body] + rotation @ np.asarray(self.wall.point)
        wall_geom.pos = point_world + CONTACT_RADIUS * normal_world
        # the plane's +z faces free space, i.e. -normal
        quaternion = np.zeros(4)
        mujoco.mju_quatZ2Vec(quaternion, -normal_world)
        wall_geom.quat = quaternion
        return spec.compile()

    # --- the Plant interface ------------------------------------------------------------------------------------
    def reset(self, positions, velocities) -> None:
        """Put the arm at (q, q') (commanded joints, ``joint_names`` order), time 0; check the contact stiffness."""
        n = len(self.joint_names)
        q = np.asarray(positions, dtype=float).reshape(-1)
        dq = np.asarray(velocities, dtype=float).reshape(-1)
        if q.shape != (n,) or dq.shape != (n,):
            raise ConfigurationError(f'reset needs {n} positions and {n} velocities, got {q.size} and {dq.size}')
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise ConfigurationError(f'reset state must be finite, got q = {q.tolist()}, dq = {dq.tolist()}')
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[self._qpos_index] = q
        data.qvel[self._dof_index] = dq
        mujoco.mj_forward(model, data)
        self._require_integrable_contact()
        self.time = 0.0

    @property
    def position(self) -> np.ndarray:
        return self.data.qpos[self._qpos_index].copy()

    @property
    def velocity(self) -> np.ndarray:
        return self.data.qvel[self._dof_index].copy()

    def check_wall(self, wall) -> None:
        """The wall is compiled into the MuJoCo model: it cannot change while the plant exists."""
        if wall != self.wall:
            raise ConfigurationError("the MuJoCo plant's wall is compiled into its model: set wall.* in the parameter "
                                     'file and restart the simulator')

    def set_wall(self, wall) -> None:
        self.check_wall(wall)

    def joint_state(self):
        """(q, q') as tuples of floats."""
        return tuple(self._qpos[self._qpos_index].tolist()), tuple(self._qvel[self._dof_index].tolist())

    def sample(self):
        """(q, q', W) as tuples of floats: what a loop reads each step (W: ``contact_wrench``, base frame)."""
        q, dq = self.joint_state()
        return q, dq, tuple(self.contact_wrench().tolist())

    def holding_torque(self) -> np.ndarray:
        """What holds the arm against its own weight, as MuJoCo computes it (its bias forces: gravity, and the
        Coriolis terms of the motion)."""
        return self.bias_torque()

    def contact_point(self) -> np.ndarray:
        """The tool's contact point (m, base frame)."""
        return self._base_rotation.T @ (self.data.site_xpos[self._contact_site] - self._base_position)

    def contact_jacobian(self) -> np.ndarray:
        """d(contact point)/dq (3 x n, base frame, commanded joints in ``joint_names`` order)."""
        jacobian = np.zeros((3, self.model.nv))
        mujoco.mj_jacSite(self.model, self.data, jacobian, None, self._contact_site)
        return self._base_rotation.T @ jacobian[:, self._dof_index]

    def link_position(self, link: str) -> np.ndarray:
        """Origin (m, base frame) of a URDF link at the current state."""
        try:
            body = self.model.body(link).id
        except KeyError:
            raise ConfigurationError(f'{link!r} is not a link of the model') from None
        return self._base_rotation.T @ (self.data.xpos[body] - self._base_position)

    def bias_torque(self) -> np.ndarray:
        """C(q, q') q' + g(q) (N m, commanded joints) at the current state, as MuJoCo computes it."""
        return self.data.qfrc_bias[self._dof_index].copy()

    def acceleration(self, torque) -> np.ndarray:
        """q'' (rad/s^2) MuJoCo computes at the current state for ``torque``, without stepping."""
        self.data.qfrc_applied[self._dof_index] = torque
        mujoco.mj_forward(self.model, self.data)
        return self.data.qacc[self._dof_index].copy()

    def contact_point_velocity(self) -> np.ndarray:
        """The contact point's velocity (m/s, base frame)."""
        velocity = np.zeros(6)  # [angular; linear], world axes
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._contact_site, velocity, 0)
        return self._base_rotation.T @ velocity[3:]

    def contact_force(self) -> np.ndarray:
        """The force (N, base frame) the arm exerts on the wall, from MuJoCo's constraint solver."""
        data = self.data
        force_world = np.zeros(3)
        wrench = np.zeros(6)
        for i in range(data.ncon):
            contact = data.contact[i]
            if contact.efc_address < 0:
                continue
            mujoco.mj_contactForce(self.model, data, i, wrench)
            # The contact frame's rows are the normal (pointing from geom1 towards geom2) and the tangents, and the
            # force is the one geom1 exerts on geom2. MuJoCo's collider orders the pair by geom type (the plane
            # first), so the sign depends on which of the two is geom2.
            on_geom2 = contact.frame.reshape(3, 3).T @ wrench[:3]
            force_world += on_geom2 if contact.geom[1] == self._wall_geom else -on_geom2
        return self._base_rotation.T @ force_world

    def contact_wrench(self) -> np.ndarray:
        """[F; (c - o) × F] (N, N m, base frame): the contact force and its moment about the tool origin, with the
        lever c - o = R_tool contact_offset (the contact sphere's radius lies along the wall normal, so the moment
        of a frictionless force does not depend on it)."""
        force = self.contact_force()
        fx, fy, fz = force.tolist()
        if fx == 0.0 and fy == 0.0 and fz == 0.0:  # free space: no force, no moment (most steps: skip the lever)
            return np.zeros(6)
        lever = self._base_rotation.T @ (self.data.site_xmat[self._contact_site].reshape(3, 3) @ self.contact_offset)
        lx, ly, lz = lever.tolist()
        # lever x force by components: np.cross costs about 30 us a call, more than the step's own MuJoCo work
        return np.array([fx, fy, fz, ly * fz - lz * fy, lz * fx - lx * fz, lx * fy - ly * fx])

    def step(self, torque, dt: float) -> None:
        """Hold ``torque`` for dt (which must be the control period) in ``substeps`` MuJoCo steps.

        Written for speed (it runs at the control rate): cached views of MuJoCo's arrays, scalar checks.
        """
        if dt != self.control_period and abs(dt - self.control_period) > 1e-12 * self.control_period:
            raise ConfigurationError(f'this plant was built for a control period of {self.control_period:g} s, '
                                     f'stepped with dt = {dt!r}')
        try:
            self._torque[self._dof_index] = torque
        except (TypeError, ValueError):
            raise ConfigurationError(f'torque must be {len(self.joint_names)} numbers, got {torque!r}') from None
        if not np.isfinite(self._torque).all():
            self._torque[:] = 0.0
            raise ConfigurationError(f'torque must be finite, got {list(torque)}')
        model, data = self.model, self.data
        self._saved_qpos[:] = self._qpos
        self._saved_qvel[:] = self._qvel
        warnings_before = self._instability_warnings()
        self._qfrc_applied[:] = self._torque
        # The position and velocity stages of the current state are up to date (every state change ends in
        # mj_forward), so the first substep only recomputes the acceleration stage for the new torque; this equals
        # mj_step (which would redo the whole forward pass) without its state checks, made below instead.
        mujoco.mj_forwardSkip(model, data, mujoco.mjtStage.mjSTAGE_VEL, 0)
        self._integrate(model, data)
        for _ in range(self.substeps - 1):
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)  # contacts and forces of the state reached (contact_force, contact_point)
        # MuJoCo itself resets the data (with a warning) on a NaN, infinite or huge qpos, qvel or qacc.
        reset_by_mujoco = self._instability_warnings() != warnings_before
        fastest = float(np.abs(self._qvel).max())  # NaN fails the comparison below
        if reset_by_mujoco or not (fastest <= self.max_joint_speed and math.isfinite(math.fsum(self._qpos))):
            reached = ('a non-finite or huge state, which MuJoCo reset' if reset_by_mujoco
                       else f"q' = {np.round(self._qvel[self._dof_index], 4).tolist()} rad/s, limit "
                            f'{self.max_joint_speed:g}')
            self._qpos[:] = self._saved_qpos
            self._qvel[:] = self._saved_qvel
            self._qfrc_applied[:] = 0.0
            data.time = self.time
            mujoco.mj_forward(model, data)
            raise DivergenceError(f'the MuJoCo plant diverged at t = {self.time + dt:.4f} s ({reached}); the state '
                                  'is left at its last finite value: check the control rate, the gains, the '
                                  'contact stiffness and substeps')
        self.time += dt

    def _instability_warnings(self) -> int:
        """How often MuJoCo has reset the data for a bad qpos, qvel or qacc (three counters read as ints: a
        fancy-indexed sum costs more than a whole substep's bookkeeping)."""
        counts = self._warnings
        bad_qpos, bad_qvel, bad_qacc = _INSTABILITY_WARNINGS
        return int(counts[bad_qpos]) + int(counts[bad_qvel]) + int(counts[bad_qacc])

    # --- checks -------------------------------------------------------------------------------------------------
    def normal_inverse_mass(self) -> float:
        """Exact inverse mass (1/kg) of the contact point along the wall normal, n J M^-1 J^T n, at this state."""
        model, data = self.model, self.data
        jacobian = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacobian, None, self._contact_site)
        normal = self._base_rotation @ np.asarray(self.wall.normal)
        row = normal @ jacobian
        solved = np.zeros(model.nv)
        mujoco.mj_solveM(model, data, solved.reshape(1, -1), row.reshape(1, -1))
        return float(row @ solved)

    def _require_integrable_contact(self) -> None:
        """Refuse a wall the MuJoCo step cannot integrate: ω h and the damper's D A h must stay within the limit.

        The inverse mass is the larger of the exact one along the normal at this pose and MuJoCo's pose-independent
        estimate Ã (which exceeded the exact one at the paper's contact poses by about 1.5 times).
        """
        h = self.model.opt.timestep
        inverse_mass = max(self.normal_inverse_mass(), self.approximate_inverse_mass)
        frequency = math.sqrt(self.wall.stiffness * inverse_mass)
        damping_rate = self.wall.damping * inverse_mass
        limit = MAX_CONTACT_FREQUENCY_STEP[self.integrator]
        if frequency * h > limit or damping_rate * h > limit:
            raise ConfigurationError(
                f'the wall (stiffness {self.wall.stiffness:g} N/m, damping {self.wall.damping:g} N s/m) against the '
                f'tool\'s apparent mass {1.0 / inverse_mass:.4g} kg is too stiff for the MuJoCo step {h:.3g} s '
                f'(omega h = {frequency * h:.3g}, D h / m = {damping_rate * h:.3g}, limit {limit:g} for '
                f'{self.integrator}): raise substeps or lower the stiffness')
