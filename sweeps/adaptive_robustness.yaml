# The adaptive law (the paper's Case 2) over ten periods of the reference: its adaptation gain gamma (Gamma = gamma I;
# larger adapts more slowly) and today's remedies for weight drift (none: the paper's law; sigma: switching
# sigma-modification; projection: onto |w_i| <= weight_bound). The per-period figures show whether the contact force
# and the weights drift from one lap to the next.
name: adaptive_robustness
description: Adaptive law over ten periods, adaptation gain x drift remedy.
scenarios: [case2_adaptive]
periods: 10
vary:
  impedance_controller.adaptive.gamma:
    values: [0.02, 0.05, 0.1, 0.2, 0.5]
  impedance_controller.adaptive.robustness:
    values: [none, sigma, projection]
