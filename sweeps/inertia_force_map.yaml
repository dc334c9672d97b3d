# Target inertia M (both task axes) x wall stiffness for the force-cancel law on the paper's arm: the simulated peak
# contact force against eq. 13's prediction (fc_impedance.analysis.inertia_tuning). Below the arm's apparent mass
# (0.168 kg along x where the reference enters the wall) the force-cancel law pushes harder than Hogan's; the
# smallest M are too fast for 1 kHz and the sampled-stability check refuses them (rows "unstable", not run).
name: inertia_force_map
description: Force-cancel peak contact force against eq. 13's prediction, target inertia x wall stiffness.
scenarios: [case1_force_cancel]
set:
  simulator.duration_s: 4.0
vary:
  impedance_controller.impedance.inertia:
    grid: {start: 0.03, stop: 0.6, num: 12, scale: log}
  simulator.wall.stiffness:
    grid: {start: 5.0e3, stop: 5.0e5, num: 12, scale: log}
    also: [impedance_controller.stability.contact_stiffness]
