# The 7-joint Franka Panda (example-robot-data's URDF) against a vertical wall, adaptive law (eq. 14, update law 19, in
# task space, docs/task_space.md) with the contact gate (docs/adaptive.md): no force sensor; the URDF's gravity as a
# feedforward, so that h(t) learns only what the URDF does not know. The tool (panda_hand_tcp, pointing down) tracks
# a vertical circle in the base x-z plane that cuts 2 cm into the wall x = 0.58 m, orientation held (task: pose).
# The finger joints are locked closed. config/panda_wall_adaptive_long.yaml is this scenario for 20 periods.
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 1000.0
    joint_names: [panda_joint1, panda_joint2, panda_joint3, panda_joint4, panda_joint5, panda_joint6, panda_joint7]
    robot_description_file: package://example-robot-data/robots/panda_description/urdf/panda.urdf
    base_frame: panda_link0
    tool_frame: panda_hand_tcp
    locked_joints: ['*:0.0']

simulator:
  ros__parameters:
    duration_s: 5.0             # the contact is over by 3.6 s
    physics_substeps: 1         # one RK4 step per period: the wall's mode has omega h = 0.23 (RK4's limit here: 1);
                                # 16 substeps move the peak by 1.5e-8 (hogan, force-cancel) / 3.1e-6 (adaptive)
    # IK of the circle's start (0.5, 0, 0.4) m with the tool pointing down (rpy = [pi, 0, 0]).
    initial_positions: [0.0, -0.1872, 0.0, -2.0933, 0.0, 1.9061, 0.7854]
    initial_velocities: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    max_joint_speed: 10.0
    wall:
      point: [0.58, 0.0, 0.0]
      normal: [1.0, 0.0, 0.0]
      stiffness: 50000.0
      damping: 0.0

impedance_controller:
  ros__parameters:
    joint_states:                  # another publisher of our joints: counted and ignored here (lockstep
      second_source: ignore        # reproductions); real time / a real arm: fault (the node's default)
    mode: adaptive
    task: pose
    impedance:                     # x, y, z (kg, N s/m, N/m), then rx, ry, rz (kg m^2, N m s/rad, N m/rad)
      inertia: [0.5, 0.5, 0.5, 0.05, 0.05, 0.05]
      damping: [70.0, 70.0, 70.0, 3.0, 3.0, 3.0]
      stiffness: [1000.0, 1000.0, 1000.0, 50.0, 50.0, 50.0]
    nullspace:
      stiffness: 10.0
      damping: 2.0
    effort_limits: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]   # the URDF's
    adaptive:                      # chosen by measurement, docs/adaptive.md (the impedance is panda_wall_hogan's)
      gamma: 0.1
      # 3 values per task axis (position, cross, rate weights of Q): the paper's x axis for translations, scaled for
      # the rotation axes.
      lyapunov_q: [20000.0, 3000.0, 600.0, 20000.0, 3000.0, 600.0, 20000.0, 3000.0, 600.0,
                   200.0, 30.0, 6.0, 200.0, 30.0, 6.0, 200.0, 30.0, 6.0]
      basis_terms: 21
      basis_period_s: 10.0         # the reference's period (refused otherwise)
      basis_constant: 1.0          # the constant term learns as fast as the harmonics (0.1: 100 times slower)
      feedforward: gravity         # without it the free-space error (40 N of gravity) exceeds the 20 N contact force
      initial_weights_x: [0.0]     # the feedforward holds the arm: h(0) = 0 on every axis
      initial_weights_y: [0.0]
      initial_weights_z: [0.0]
      # The contact gate. Measured: free-space |K e + B e'| up to 8.5 N (MuJoCo with the mismatch of
      # bench/model_mismatch.py, first period; 2.6 N on the builtin plant), 15 N at the median of a contact; 10 N is
      # crossed about 0.25 s after the touch (the force builds slowly: K = 1000 N/m).
      contact_force_n: 10.0
      contact_hold_s: 0.6          # the contact's tail below 10 N (0.3 s) + 5 time constants of the slow mode (62 ms)
      contact_lookback_s: 0.3      # covers the 0.25 s between touch and detection
      leak_rate: 0.01              # towards h(0) = 0 while adapting: a memory of 100 s (10 periods)
    stability:
      contact_stiffness: 50000.0

trajectory:
  ros__parameters:
    kind: circle
    center: [0.5, 0.0, 0.5]
    normal: [0.0, -1.0, 0.0]       # the base x-z plane; starts at the bottom, centre - [0, 0, radius]
    radius: 0.1
    period_s: 10.0
    start_phase: 0.0
    orientation_rpy: [3.141592653589793, 0.0, 0.0]
