# The default of `walker walk` until the double-support set (params_drake.yaml) replaced it: as-built double
# support (the trailing leg switches to swing at contralateral heel strike), stance fraction 0.55.
# Controller parameters re-tuned for the Drake re-implementation (walker).
# Overrides of the authors' 53 optimised parameters (MODEL_SPEC §4.3) plus the state machine's StepDur.
#
# Why: with the authors' set the Drake model slows from 1.3 to 0.4 m/s and falls at 6.7 s. A first re-tune
# changed theta_ref only (params_drake_theta0.yaml) and walked 100 s, but its basin was so narrow that a
# rounding-level change of the implementation (exact 1-ms delays, compiled kinematics) made it fall at 7.7 s.
# This set was selected for robustness:
#   1. CMA-ES (results/tuning/walking-multistart-15s/run.json): 19 parameters (theta_ref, StepDur, the 8
#      foot-placement gains, the 4 swing targets, the 5 trunk-balance gains of M3), sigma 0.02, each candidate
#      walked 15 s from 1.2 AND 1.4 m/s, cost = mean of (paper eq. 22-23 + 0.2 (z_cadence^2 + z_stance^2)
#      + 10 (v - 1.3)^2); this set is generation 17, candidate 10 (cost 1005.03).
#   2. Screening (results/tuning/robustness_screen.csv): the 47 candidates of two such runs that walked both
#      starts were walked 60 s from the spec's 1.3 m/s (17 survived), 100 s (13 at > 1.1 m/s), 60 s from 1.15
#      and from 1.45 m/s (7 survived all); of those 7 this one walked longest in a 200-s walk (191 s; rechecked
#      with the ground-edge stop: it walks to the edge of the 400-m ground, 189 s, 242 m on a curving path).
# Measured with this set (walker walk --duration 100): see results/walking/drake-no-ds-100s/summary.json.
# StepDur: the paper calls the 0.3-s early swing "chosen in an ad-hoc way"; with 0.5 s fixed no balance
# setting tried left 126-130 steps/min (human 114.7 +- 5.6; the authors' own model 127-137).
# Changed (authors' value -> this set):
#   theta0          -0.127748 -> -0.140095
#   step_duration_s  0.500000 ->  0.533409   (FSM StepDur: early swing 0.320 s, late-swing plan 0.213 s)
#   cd_early         0.470751 ->  0.442203
#   cv_early         0.173853 ->  0.195210
#   cd_lat_early     0.133702 ->  0.210506
#   cv_lat_early     0.309093 ->  0.294238
#   cd_late          0.298493 ->  0.291999
#   cv_late          0.196032 ->  0.216062
#   cd_lat_late      0.015520 ->  0.009483
#   cv_lat_late      0.343119 ->  0.376523
#   swh_early        0.437200 ->  0.445781
#   swk_early        2.039400 ->  2.087510
#   swh_late        -0.206200 -> -0.172008
#   swk_late         3.115400 ->  3.113837
#   kp_GLU           0.486184 ->  0.454547
#   kd_GLU           0.128572 ->  0.127624
#   kp_HFL           0.159928 ->  0.157176
#   kd_HFL           0.130386 ->  0.136339
#   k_HAM_GLU        1.296063 ->  1.268272
step_duration_s: 0.5334089795927315
params:
  theta0: -0.14009547156739754
  cd_early: 0.44220328538186915
  cv_early: 0.19521023110016827
  cd_lat_early: 0.21050594152292756
  cv_lat_early: 0.29423823654811404
  cd_late: 0.2919991493391554
  cv_late: 0.21606175622467888
  cd_lat_late: 0.009482562940113133
  cv_lat_late: 0.37652298275086843
  swh_early: 0.44578052596098505
  swk_early: 2.0875104119631605
  swh_late: -0.17200837420149817
  swk_late: 3.1138371084123837
  kp_GLU: 0.45454683317104844
  kd_GLU: 0.1276238698803107
  kp_HFL: 0.15717612963217403
  kd_HFL: 0.13633893243962783
  k_HAM_GLU: 1.2682718287275336
