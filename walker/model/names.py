"""Names and paper numbers shared by the body, the studies and the tuner, in one Drake-free place.

:mod:`walker.body.plant`, :mod:`walker.body.perturbation`, :mod:`walker.studies.push` and the tuner's
cost (:mod:`walker.tuning.objectives`) all use these; they live in the lowest layer so that each of
them imports one definition.
"""

#: The discrete contact solvers walker knows (Drake's ``discrete_contact_approximation`` names).
#: TAMSI is deprecated in Drake 1.51 and removed in later releases:
#: :func:`walker.body.plant.available_contact_solvers` says which ones the installed Drake has.
CONTACT_SOLVERS = ("tamsi", "sap", "similar", "lagged")

#: the named horizontal push directions (relative to the heading and the stance leg at the onset)
PUSH_DIRECTIONS = ("forward", "backward", "medial", "lateral")

#: the angle [deg] of each named direction in :func:`walker.body.perturbation.push_direction_angle`'s
#: convention (0° forward, turning toward the stance leg's side)
DIRECTION_ANGLE_DEG = {"forward": 0.0, "lateral": 90.0, "backward": 180.0, "medial": 270.0}

#: the paper's push thresholds [N]: the largest 0.2-s pulse at the trunk survived (Ramadan et al. 2022,
#: "Robustness to perturbations")
PAPER_PUSH_N = {"lateral": 340.0, "medial": 305.0, "forward": 165.0, "backward": 130.0}
