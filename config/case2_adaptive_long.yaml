# Case 2 run for 60 laps (10 minutes), as a user leaves a controller running: the adaptive law (eq. 14, update law 19)
# with the contact gate of fc_impedance.core.adaptation (docs/adaptive.md). The rest is config/case2_adaptive.yaml: no
# dynamic model, no force sensor, the paper's gains and initial weights. With the paper's law as printed the peak
# contact force grows by about 6 N a lap (139.6 N in lap 1, 695 N in lap 60); with the gate it stays within 1 %.
/**:
  ros__parameters:
    use_sim_time: true
    control_rate_hz: 1000.0

simulator:
  ros__parameters:
    duration_s: 600.0             # 60 periods of the reference; a whole number of them (refused otherwise)
    physics_substeps: 4
    initial_positions: [0.0022, 1.5019]
    initial_velocities: [0.0, 0.0]
    arm:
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
    mode: adaptive
    impedance:
      inertia: [0.15, 0.15]
      damping: [100.0, 100.0]
      stiffness: [3000.0, 3000.0]
    model:                         # only link_lengths are used by the adaptive law (kinematics)
      link_lengths: [0.75, 0.75]
    adaptive:
      gamma: 0.1                   # Gamma = 0.1 I (21x21)
      lyapunov_q: [20000.0, 0.0, 3000.0, 0.0,
                   0.0, 140000.0, 0.0, 1200.0,
                   3000.0, 0.0, 600.0, 0.0,
                   0.0, 1200.0, 0.0, 300.0]
      basis_terms: 21
      basis_period_s: 10.0         # our reading: the paper does not state it; the reference period
      basis_constant: 0.1          # our reading: makes h(0) = [-3, 5] agree with w(0) = [-30 ...], [50 ...]
      initial_weights_x: [-30.0]   # w1(0) = [-30, 0, ..., 0]
      initial_weights_y: [50.0]    # w2(0) = [50, 0, ..., 0]
      # The contact gate. Measured on this arm (docs/adaptive.md): |K e + B e'| stays below 10.8 N in free space
      # and is 108 N at the median of a contact; 15 N is crossed 14 ms after the touch.
      contact_force_n: 15.0        # above this the arm is taken to be in contact: no adaptation
      contact_hold_s: 0.2          # nor for this long after (the recovery from the wall: 5 time constants of 32 ms)
      contact_lookback_s: 0.1      # on entering contact the weights go back 0.1 s: undoes the 14 ms before detection
      leak_rate: 0.01              # towards w(0) while adapting: a memory of 100 s (10 laps), a stationary state
    stability:
      contact_stiffness: 50000.0

trajectory:
  ros__parameters:
    kind: circle
    center: [0.8, 1.0]
    radius: 0.2
    period_s: 10.0
    start_phase: 0.0
