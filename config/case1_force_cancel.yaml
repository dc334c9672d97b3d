# Case 1, force-cancel impedance controller (eq. 12): model known, no force sensor.
# Huang, Lee & Du, section 5. One ROS 2 parameter file for the whole graph: the nodes read their own section,
# and the offline runner (fc-reproduce) reads the same file.
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 1000.0

simulator:
  ros__parameters:
    duration_s: 10.0
    physics_substeps: 4            # RK4 steps per control period; halving changes the peak force < 1e-8
    initial_positions: [0.0022, 1.5019]   # end effector at (0.80, 0.75) m: 5 cm below the reference
    initial_velocities: [0.0, 0.0]
    arm:                           # the true arm: m, l, lc, I of section 5
      link_masses: [0.5, 0.5]
      link_lengths: [0.75, 0.75]
      com_distances: [0.375, 0.375]
      link_inertias: [0.0234, 0.0234]
      gravity: 9.81
    wall:
      point: [0.95, 0.0, 0.0]      # the plane x = 0.95 m of base_link (the paper's x-y plane)
      normal: [1.0, 0.0, 0.0]
      stiffness: 50000.0
      damping: 0.0

impedance_controller:
  ros__parameters:
    joint_states:                  # another publisher of our joints: counted and ignored here (lockstep
      second_source: ignore        # reproductions); real time / a real arm: fault (the node's default)
    mode: force_cancel
    impedance:                     # M = 0.15 I, B = 100 I, K = 3000 I (diagonals)
      inertia: [0.15, 0.15]
      damping: [100.0, 100.0]
      stiffness: [3000.0, 3000.0]
    model:                         # Case 1: the controller knows the arm exactly
      link_masses: [0.5, 0.5]
      link_lengths: [0.75, 0.75]
      com_distances: [0.375, 0.375]
      link_inertias: [0.0234, 0.0234]
      gravity: 9.81
    stability:
      contact_stiffness: 50000.0   # the sampled-stability check assumes this environment

trajectory:
  ros__parameters:
    kind: circle
    center: [0.8, 1.0]
    radius: 0.2
    period_s: 10.0
    start_phase: 0.0
