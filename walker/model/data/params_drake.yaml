# Controller parameters re-tuned for the Drake re-implementation (walker): the default of `walker walk`.
# Overrides of the authors' 53 optimised parameters (MODEL_SPEC §4.3), the state machine's StepDur and a
# double-support window (double_support_s; the original has none, MODEL_SPEC §8 item 12).
#
# Why: with the authors' set the Drake model slows from 1.3 to 0.4 m/s and falls (4.8 s). The previous default
# (params_drake_no_ds.yaml, as-built double support) walks 100 s at 116.5 steps/min but with a stance fraction
# of 0.55 (human 0.603 +- 0.011): the trailing leg is switched to swing control at the contralateral heel strike.
# Keeping it under its stance reflexes for ~37 ms raises the stance fraction into the human range.
# How this set was found:
#   1. CMA-ES (results/tuning/walking-double-support/run.json) from params_drake_no_ds.yaml with
#      double_support_s = 0.04: 20 parameters (double_support_s, theta_ref, StepDur, the 8 foot-placement
#      gains, the 4 swing targets, the 5 trunk-balance gains of M3), sigma 0.02, each candidate walked 15 s
#      from 1.2 AND 1.4 m/s, cost = mean of (paper eq. 22-23 + 0.2 (z_cadence^2 + z_stance^2)
#      + 20 (v_end - 1.25)^2); stopped after 32 generations; this set is generation 26, candidate
#      6 (cost 1003.04).
#   2. Screening (results/tuning/robustness_screen.csv): of the 25 candidates that walked both starts, 12
#      walked 60 s from 1.3 m/s; of the 5 with speed, cadence and stance fraction in the human range, 2 walked
#      100 s from 1.3 and 60 s from 1.15 and from 1.45 m/s; this one is the faster (1.22 m/s) and also walks
#      60 s with the SAP contact solver; asked for 200 s it walks to the edge of the 400-m ground (160.7 s).
# (Tuned and screened with the TAMSI contact solver, the default then.) With SAP, the default since the move to
# current Drake: 100 s on Drake 1.51.1, a fall at 51.6 s on 1.58.0 (README, "Contact solver").
# Measured with this set: results/walking/drake-100s/summary.json.
# Changed (authors' value -> this set):
#   double_support_s  0.000000 ->  0.036668   (the trailing leg keeps its stance reflexes 36.7 ms after heel strike)
#   theta0           -0.127748 -> -0.120670
#   step_duration_s   0.500000 ->  0.547755   (FSM StepDur: early swing 0.329 s, late-swing plan 0.219 s)
#   cd_early          0.470751 ->  0.475599
#   cv_early          0.173853 ->  0.153001
#   cd_lat_early      0.133702 ->  0.167258
#   cv_lat_early      0.309093 ->  0.308857
#   cd_late           0.298493 ->  0.290337
#   cv_late           0.196032 ->  0.242410
#   cd_lat_late       0.015520 ->  0.001649
#   cv_lat_late       0.343119 ->  0.429233
#   swh_early         0.437200 ->  0.474722
#   swk_early         2.039400 ->  2.140889
#   swh_late         -0.206200 -> -0.259618
#   swk_late          3.115400 ->  3.062283
#   kp_GLU            0.486184 ->  0.451555
#   kd_GLU            0.128572 ->  0.140157
#   kp_HFL            0.159928 ->  0.166137
#   kd_HFL            0.130386 ->  0.145906
#   k_HAM_GLU         1.296063 ->  1.266893
step_duration_s: 0.5477554645732351
double_support_s: 0.03666769383541583
params:
  theta0: -0.1206704406588589
  cd_early: 0.47559851609367
  cv_early: 0.15300068630480793
  cd_lat_early: 0.16725771995733246
  cv_lat_early: 0.3088571015976538
  cd_late: 0.2903371524851863
  cv_late: 0.24241000661797907
  cd_lat_late: 0.0016493235894250967
  cv_lat_late: 0.42923338809912415
  swh_early: 0.47472176885524786
  swk_early: 2.1408889273777105
  swh_late: -0.2596177729373992
  swk_late: 3.0622825905466313
  kp_GLU: 0.45155526041757793
  kd_GLU: 0.14015737825928987
  kp_HFL: 0.16613692077019332
  kd_HFL: 0.14590566563913004
  k_HAM_GLU: 1.2668925405327383
