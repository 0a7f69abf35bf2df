study: center-out
model: improved
leg: left
period_s: 0.001
muscle_substeps: 0
force_distribution: as_built
force_distribution_iterations: 0
distribution_exclude: model
reflex_udot_start: model
internal_model_limits: model
muscle_start: model
torque_lead_s: -1.0
planner_integration: model
reflex_hold: model
state_estimate_hold: model
torque_hold: model
activation_hold: model
torque_lead_joints: all
targets: model
state_estimate_tau_s: 0.01
trunk_height_m: 1.5
hold_other_leg: true
settle_s: 0.0
workers: 1
center_out:
  movement_time_s: 0.5
  targets_m:
  - [0.701, -0.935, -0.208]
  - [0.706, -0.939, -0.1]
  - [0.701, -0.935, 0.008]
  - [-0.17, -1.066, -0.206]
  - [-0.166, -1.075, -0.1]
  - [-0.168, -1.071, -0.03]
  - [0.238, -1.172, -0.279]
  - [0.272, -1.171, 0.083]
  - [0.017, -1.215, 0.083]
  - [0.52, -1.047, 0.086]
  - [0.52, -1.047, -0.286]
  - [0.017, -1.215, -0.283]
  ankle_rad: [1.44, 1.44, 1.44, 2.08, 2.09, 2.1, 1.45, 1.45, 1.45, 1.75, 1.45, 1.45]
sinusoid:
  frequency_hz: 1.0
  duration_s: 10.0
  posture_a: [2.2357, -0.1174, 3.0791, 2.045]
  posture_b: [2.7365, 0.1174, 1.883, 1.4415]
random:
  movement_times_s: [0.1, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0]
  movements_per_time: 100
  range_source: authors_runs
  range_fraction_low: 0.15
  range_fraction_high: 0.85
  seed: 0
