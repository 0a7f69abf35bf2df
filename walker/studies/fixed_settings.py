"""Named settings of the fixed-trunk model (``ReachScenario.model``, issue 11).

The authors ran the fixed-trunk studies with a separate Simulink model
(``RamadanModel_fixed2.slx``, MODEL_SPEC §7.1) that is not available; only its recorded
outputs are. Replaying those through our blocks (:mod:`walker.studies.authors_replay`) shows where it differs
from the walking model as built, and each difference is a field of the reach scenario:

============================  ===============  =====================================================
field                         ``as_built``     ``authors_fixed`` (fits their recorded runs)
============================  ===============  =====================================================
force_distribution_iterations 6 (paper: 7)     15 (sharp minimum of the torque error in 12 of 13 runs)
distribution_exclude          none             GAS left out in the random runs, kept in ``out1_muscle``
                                               (sinusoid) and ``out_muscle_b`` (centre-out)
reflex_udot_start             zero (spike)     u0: the u̇ filter starts settled (no start-up burst)
targets                       as built         joint-space targets recovered from their recorded jerk
planner_integration           explicit         implicit: the desired acceleration held over a period is
                                               planned from the state measured at its start (their
                                               model is continuous; as built it is one period behind)
reflex_hold                   zoh              foh: the stretch reflex's four 2.5-ms filters in first-
                                               order hold (follow the continuous filters; the zero-
                                               order hold lags h/2 and breaks DER(l_ce) = LPF(v_ce))
state_estimate_hold           zoh              foh: the same for the state estimate's 10-ms LPF
activation_hold               start            midpoint: the muscles integrate the stimulation held
                                               at its mid-period value, extrapolated from the last
                                               period (the first-order hold of dA/dt = (S − A)/τ_A)
torque_hold                   start            midpoint: the plant holds the muscle force of the
                                               period's middle, F + h/2·dF/dt (the continuous
                                               force's mean over the period to first order)
============================  ===============  =====================================================

The last four are the discretisation of a continuous model: each zero-order hold of the as-built
diagram reads a continuous signal h/2 late (or, in the reflex, with a spurious lead), and at
fast movements (0.3 s) those half periods, like the planner's one period, matter.

``as_built`` targets: centre-out = inverse kinematics of the ankle end points of
``out_muscle_b``, sinusoid = its end postures, random = sampled. ``authors_recorded``: the
targets the authors' planner was given (``walker/model/data/authors_fixed_trunk_targets.json``).

``improved`` (beyond the authors' model, with the trunk fixed): the authors' setting with the
:data:`IMPROVED` changes — the muscles start in isometric equilibrium with the posture-holding
forces instead of slack (``muscle_start``) and the internal model's state estimate is undelayed
(``state_estimate_tau_s = 0``); the README's fixed-trunk tables give its numbers and those of
the other options tried (``torque_lead_s``, ``internal_model_limits``, ``min_stimulation``).

A field left at ``"model"`` (or 0 for the iterations) takes the value of the named setting;
any other value overrides it, so ``--set model=authors_fixed --set force_distribution_iterations=20``
varies one ingredient around the authors' setting.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..model.params import DATA_DIR
from ..supraspinal.internal_model import AUTHORS_FIXED_ITERATIONS, FORCE_DISTRIBUTION_METHODS, excluded_columns

MODELS = ("as_built", "authors_fixed", "improved")
TARGET_SOURCES = ("as_built", "authors_recorded")

#: per study, the muscles the authors' recorded runs leave out of the force distribution
AUTHORS_EXCLUDE = {"center-out": (), "sinusoid": (), "random": ("GAS",)}


@dataclass(frozen=True)
class FixedSetting:
    """The effective fixed-trunk setting of a scenario (what :func:`effective_setting` resolves)."""

    model: str
    force_distribution: str
    iterations: int | None  # None = nnls
    exclude: tuple
    udot_start: str
    targets: str
    state_estimate_tau_s: float
    limit_aware: bool = False
    torque_lead_s: float = 0.0
    muscle_start: str = "slack"
    planner_integration: str = "explicit"
    reflex_hold: str = "zoh"
    state_estimate_hold: str = "zoh"
    torque_hold: str = "start"
    activation_hold: str = "start"

    def as_dict(self) -> dict:
        return {"model": self.model, "force_distribution": self.force_distribution, "iterations": self.iterations,
                "distribution_exclude": list(self.exclude), "reflex_udot_start": self.udot_start, "targets": self.targets,
                "state_estimate_tau_s": self.state_estimate_tau_s,
                "internal_model_limits": "predicted" if self.limit_aware else "ignored", "torque_lead_s": self.torque_lead_s,
                "muscle_start": self.muscle_start, "planner_integration": self.planner_integration,
                "reflex_hold": self.reflex_hold, "state_estimate_hold": self.state_estimate_hold,
                "torque_hold": self.torque_hold, "activation_hold": self.activation_hold}


#: the filter discretisations of ``authors_fixed`` (and ``improved``)
AUTHORS_HOLDS = {"reflex_hold": "foh", "state_estimate_hold": "foh", "torque_hold": "midpoint", "activation_hold": "midpoint"}

#: what ``improved`` changes relative to ``authors_fixed``, applied by :func:`effective_setting`
IMPROVED = {"state_estimate_tau_s": 0.0, "internal_model_limits": "ignored", "torque_lead_s": 0.0,
            "muscle_start": "equilibrium"}


def parse_exclude(text: str) -> tuple | None:
    """``"model"`` → None (take the model's), ``"none"`` → (), ``"GAS,SOL"`` → ("GAS", "SOL") (checked)."""
    text = str(text).strip()
    if text == "model":
        return None
    if text in ("", "none"):
        return ()
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    excluded_columns(names)  # raises naming the allowed muscles
    return names


def effective_setting(scn) -> FixedSetting:
    """Resolve ``scn.model`` and the fields that override it into one :class:`FixedSetting`."""
    model = scn.model
    if model not in MODELS:
        raise ValueError(f"model = {model!r} is not one of {', '.join(MODELS)}")
    fd = scn.force_distribution
    if model == "as_built":
        it, ex, ud, tg = FORCE_DISTRIBUTION_METHODS.get(fd, AUTHORS_FIXED_ITERATIONS), (), "zero", "as_built"
    else:
        it = None if fd == "nnls" else AUTHORS_FIXED_ITERATIONS
        ex, ud, tg = AUTHORS_EXCLUDE[scn.study], "u0", "authors_recorded"
    tau = scn.state_estimate_tau_s
    if model == "improved" and tau == 0.01:  # left at the as-built default: the improved setting changes it
        tau = IMPROVED["state_estimate_tau_s"]
    if scn.force_distribution_iterations:
        if fd == "nnls":
            raise ValueError("force_distribution_iterations applies to the pseudo-inverse methods, not to nnls")
        it = int(scn.force_distribution_iterations)
    if fd == "min_stimulation":
        ex = ()  # it weights the muscles itself
    user_ex = parse_exclude(scn.distribution_exclude)
    if user_ex is not None:
        ex = user_ex

    def chosen(name, by_model):
        """The field ``name`` where it is set, else the setting's value ``by_model``."""
        value = getattr(scn, name)
        return by_model if value == "model" else value

    ud = chosen("reflex_udot_start", ud)
    tg = chosen("targets", tg)
    limits = chosen("internal_model_limits", IMPROVED["internal_model_limits"] if model == "improved" else "ignored")
    lead = IMPROVED["torque_lead_s"] if model == "improved" else 0.0
    if scn.torque_lead_s >= 0:
        lead = scn.torque_lead_s
    ms = chosen("muscle_start", IMPROVED["muscle_start"] if model == "improved" else "slack")
    pi = chosen("planner_integration", "explicit" if model == "as_built" else "implicit")
    rh, eh, th, ah = (chosen(name, AUTHORS_HOLDS[name] if model != "as_built" else as_built)
                      for name, as_built in (("reflex_hold", "zoh"), ("state_estimate_hold", "zoh"),
                                             ("torque_hold", "start"), ("activation_hold", "start")))
    return FixedSetting(model, fd, it, tuple(ex), ud, tg, float(tau), limits == "predicted", float(lead), ms, pi, rh, eh, th, ah)


@lru_cache(maxsize=1)
def authors_targets() -> dict:
    """The joint-space targets of the authors' recorded runs (``authors_fixed_trunk_targets.json``):
    ``center_out`` (24, 4), ``sinusoid_a``, ``sinusoid_b`` (4), ``random`` (100, 4) [rad], left leg."""
    d = json.loads((DATA_DIR / "authors_fixed_trunk_targets.json").read_text())
    return {"center_out": np.array(d["center_out"]["targets"]), "sinusoid_a": np.array(d["sinusoid"]["posture_a"]),
            "sinusoid_b": np.array(d["sinusoid"]["posture_b"]), "random": np.array(d["random"]["targets"])}
