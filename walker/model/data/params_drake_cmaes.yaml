# Controller parameters tuned by CMA-ES for the Drake re-implementation (overrides of the authors' set).
#
# Start: the authors' 53 parameters with theta0 = -0.14 (walker/data/params_drake.yaml).
# Command (results/tuning/walking-sigma0.005/):
#   walker tune --objective walking --set duration_s=20 --set params.theta0=-0.14 \
#       --params theta0 balance targets --sigma 0.005 --generations 10 --workers 2 --seed 2
#   (killed in generation 4 after 3 of 11 evaluations and resumed with --resume: 110 evaluations, none repeated)
# Cost (paper eq. 22-23, MODEL_SPEC 7.4, 20-s walks): start 1001.06 (d_steady 1.06 m) -> best 1000.18;
# 50 of 110 candidates walked 20 s, the generation median fell from 1992 (most fall) to 1001 (most walk).
# 100-s check (walker walk --duration 100 --params drake-cmaes): no fall, 121.6 m, 1.23 m/s,
# 128 steps/min, stance 56 % (the theta0-only set: 1.38 m/s, 129 steps/min, stance 57 %).
# Changed: theta0, the 8 balance gains and the 4 swing targets, each by a few per cent:
#   theta0         -0.127748 -> -0.142929
#   cd_early        0.470751 ->  0.473654
#   cv_early        0.173853 ->  0.184596
#   cd_lat_early    0.133702 ->  0.134596
#   cv_lat_early    0.309093 ->  0.299765
#   cd_late         0.298493 ->  0.297483
#   cv_late         0.196032 ->  0.197374
#   cd_lat_late     0.015520 ->  0.016379
#   cv_lat_late     0.343119 ->  0.343088
#   swh_early       0.437200 ->  0.421913
#   swk_early       2.039400 ->  2.079486
#   swh_late       -0.206200 -> -0.197212
#   swk_late        3.115400 ->  3.116091
params:
  theta0: -0.1429286974777692
  cd_early: 0.4736542974447408
  cv_early: 0.1845957715574575
  cd_lat_early: 0.13459616213808848
  cv_lat_early: 0.2997646668402979
  cd_late: 0.2974832559025324
  cv_late: 0.19737400458866272
  cd_lat_late: 0.016378626548246764
  cv_lat_late: 0.343088098669779
  swh_early: 0.4219128716602909
  swk_early: 2.0794863467629
  swh_late: -0.19721163849073742
  swk_late: 3.116090587127294
