# SUPERSEDED by params_drake.yaml (the default since 2026-12-13). This theta_ref-only set walked 100 s
# with the first implementation but falls at 7.7 s with the current one (same model, rounding-level
# differences): kept as the record of that first re-tune (`walker walk --params drake-theta0`).
#
# Controller parameters re-tuned for the Drake re-implementation (walker), as overrides of
# the authors' 53 optimised parameters (MODEL_SPEC §4.3, walker/data/flexiblewalker_params.json).
#
# Why: with the authors' set unchanged, the Drake model takes regular alternating steps but
# slows from 1.3 m/s to ~0.4 m/s within 3 s, steps backwards and falls at t = 6.7 s
# (TAMSI; SAP 6.1 s). The trunk-lean reference theta_ref = -theta0 of module M3 is the
# model's speed parameter (paper "Direction and speed control", MODEL_SPEC §7.1). A
# one-dimensional sweep of theta0 over 20-s walks (walker walk --set params.theta0=...):
#   theta0 = -0.110 fell at 2.1 s | -0.1277 (authors) fell at 6.7 s | -0.130 fell at 6.2 s
#   -0.135 fell at 6.3 s | -0.140 walked 20 s (and 100 s: 135.8 m, 1.36 m/s)
#   -0.150 fell at 13.1 s | -0.160 walked 20 s (29.9 m)
# Changed: theta0 only, -0.127748 -> -0.14 (trunk lean reference 7.3 deg -> 8.0 deg; the
# paper's speed study varies it within 6-8.5 deg). Everything else is the authors' value.
# The basin is narrow (0.135 and 0.150 fall); CMA-ES tuning (walker tune) is the way to a
# more robust set.
params:
  theta0: -0.14
