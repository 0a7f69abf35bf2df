"""Steady 3-D walking (paper Fig. 2): run, detect gait events, compare with human data.

``walker walk`` runs :func:`simulate_walk` from the mid-stride initial state of
MODEL_SPEC §2.9 (1.3 m/s) with the authors' 53 optimised parameters (§4.3) unless a
parameter file says otherwise, stops cleanly on the failure conditions of §2.8 ("fell at
t = … s: trunk height below 1 m"), and writes the gait analysis of :func:`analyse_gait`.

The analysis (gait events, clinical angles, nRMSE against the human reference) is
:mod:`walker.studies.gait_analysis`; the human reference (``human_reference``: ``fukuchi2018``, the
paper's own source with all four joints and SDs, by default; ``myoassist`` as an option) is loaded by
:mod:`walker.studies.human_reference`; the 53 parameters' type and tuning groups are
:class:`walker.model.params.ControllerParams` and :data:`walker.model.params.PARAM_GROUPS`.
"""
import json
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml
from pydrake.systems.analysis import Simulator

from ..body.kinematics import FOOT_ROWS, chain_kinematics
from ..body.plant import CONTACT_SOLVERS, DEFAULT_CONTACT_SOLVER, FOOT_COM, FOOT_FRICTION_RANGE, check_contact_solver, failure_reason, world_to_model
from ..diagrams import build_walker
from ..fused import build_fused_walker
from ..model.params import DATA_DIR, LEGS, MUSCLE_NAMES, PARAM_GROUPS, PARAM_NAMES, ControllerParams, params_vector, raw
from ..model.scenario import ScenarioError, dump_scenario, field, load_scenario
from ..supraspinal.planner import FREEZE_BELOW
from ..sensors.balance_frame import BALANCE_FRAMES, DEFAULT_FRAME_TAU, DEFAULT_MAX_YAW_DEG, FRAME_TAU_RANGE, MAX_YAW_RANGE_DEG
from . import plots
from .animation import write_replay
from .gait_analysis import CLINICAL, analyse_gait, clinical_angles, heel_strike_indices, markers_at
from .human_reference import DEFAULT_REFERENCE, REFERENCES, human_reference, joint_nrmse
from .reporting import advance_monitored, jsonable, progress_printer


PAPER = {
    "joint_rmse_normalized": {"hip_flexion": 0.085, "hip_adduction": 0.49, "knee_flexion": 0.18, "ankle_dorsiflexion": 0.34},
    "speed_m_s": 1.3,
    "note": "paper Fig. 2 (joint nRMSE vs human data); MODEL_SPEC §7.1: ≈1.19 m/s and 2.2 steps/s at the nominal theta_ref",
}
#: healthy young adults at comfortable speed, (mean, SD) (Fukuchi, Fukuchi & Duarte 2018, PeerJ
#: 6:e4640, via shared/reference/gait/README.md)
HUMAN = {"speed_m_s": (1.24, 0.10), "cadence_steps_per_min": (114.7, 5.6), "stance_fraction": (0.603, 0.011),
         "double_support_fraction": (0.204, 0.019)}
#: "the human range" of a measure: mean ± 2 SD of :data:`HUMAN`
HUMAN_RANGE_SD = 2.0


def human_range_check(summary: dict) -> dict:
    """``{measure: {"value", "range": [lo, hi], "inside"}}`` for the measures of :data:`HUMAN`."""
    out = {}
    for k, (mean, sd) in HUMAN.items():
        v = summary.get(k)
        lo, hi = mean - HUMAN_RANGE_SD * sd, mean + HUMAN_RANGE_SD * sd
        out[k] = {"value": v, "range": [lo, hi], "inside": None if v is None else bool(lo <= v <= hi)}
    return out

@dataclass
class WalkScenario:
    """Scenario of a walking run (every field bounded)."""

    duration_s: float = field(20.0, range=(0.01, 7200.0), doc="simulated time")
    period_s: float = field(1e-3, range=(5e-4, 2e-3), doc="plant and block period")
    contact_solver: str = field(DEFAULT_CONTACT_SOLVER, choices=CONTACT_SOLVERS,
                                doc="Drake's discrete contact approximation; only those the installed Drake has "
                                    "(TAMSI is gone after Drake 1.51)")
    controller: str = field("fused", choices=("fused", "block_diagram"),
                            doc="fused = the whole controller as one compiled Drake system (walker.fused: the same "
                                "kernels and trajectories as the block diagram, ~3x faster); block_diagram = one Drake "
                                "block per Simulink subsystem (walker.diagrams.build_walker, the reference form)")
    ground: str = field("half_space", choices=("half_space", "brick"),
                        doc="half_space: no edge; brick: the spec's 400 x 400 m brick (MODEL_SPEC §2.1), a walk ends at its edge")
    force_distribution: str = field("as_built", choices=("as_built", "paper", "nnls", "min_stimulation"))
    force_distribution_iterations: int = field(0, range=(0, 1000),
                                               doc="pseudo-inverse applications; 0 = the method's (as built 6, paper 7; "
                                                   "the authors' fixed-trunk runs fit 15)")
    reflex_udot_start: str = field("zero", choices=("zero", "u0"),
                                   doc="stretch-reflex u̇ filter at t = 0: zero state (as built, start-up spike) or u(0)")
    muscle_substeps: int = field(0, range=(0, 100), doc="0 = MuscleBank default")
    state_estimate_start: str = field("as_built", choices=("as_built", "settled"))
    reflex_filters: str = field("as_built", choices=("as_built", "settled"))
    step_duration_s: float = field(0.5, range=(0.3, 0.8),
                                   doc="FSM StepDur (MODEL_SPEC §6.1): early swing 0.6x, late-swing plan 0.4x; as built 0.5")
    double_support_s: float = field(0.0, range=(0.0, 0.15),
                                    doc="trailing leg keeps its stance reflexes this long after contralateral heel strike "
                                        "(0 as built, MODEL_SPEC §8 item 12)")
    initial_speed_m_s: float = field(1.3, range=(0.0, 2.5), doc="forward trunk velocity at t = 0 (MODEL_SPEC §2.9: 1.3)")
    steady_after_s: float = field(4.0, range=(0.0, 3600.0), doc="gait analysis ignores the start-up before this time")
    log_period_s: float = field(1e-3, range=(5e-4, 0.05), doc="a whole multiple of period_s")
    replay_fps: float = field(50.0, range=(1.0, 200.0))
    human_reference: str = field(DEFAULT_REFERENCE, choices=REFERENCES,
                                 doc="human curves of the joint nRMSE and the gait-cycle figure: fukuchi2018 (24 young "
                                     "adults, mean ± SD, four joints) or myoassist (mean only, no hip adduction)")
    heading_offset_rad: float = field(0.0, range=(0.0, 0.5),
                                      doc="direction control (walker.supraspinal.heading, paper Fig. 8): hip-roll target "
                                          "offset while the trunk heading is outside the band (heading_law = band), the "
                                          "offset's saturation (heading_law = proportional); 0 = off (as built)")
    heading_law: str = field("band", choices=("band", "proportional"),
                             doc="direction control law: band = the paper's constant offset outside the band (MODEL_SPEC "
                                 "7.1, as built); proportional = sat(heading_gain * error - heading_rate_gain * turn rate), "
                                 "saturated at heading_offset_rad (beyond the paper)")
    heading_band_deg: float = field(5.0, range=(0.0, 90.0),
                                    doc="direction control: half-width of the band around heading_target_deg (band law)")
    heading_gain: float = field(0.0, range=(0.0, 5.0),
                                doc="proportional law: hip-roll offset per heading error [rad/rad]")
    heading_rate_gain: float = field(0.0, range=(0.0, 10.0),
                                     doc="proportional law: damping, hip-roll offset per turn rate [rad per rad/s = s]")
    heading_rate_tau_s: float = field(0.5, range=(0.0, 10.0),
                                      doc="proportional law: time constant of the turn rate, the filtered derivative "
                                          "s/(tau s + 1) of the heading; 0 = the sensed trunk yaw rate (w_T_y)")
    heading_target_deg: float = field(0.0, range=(-180.0, 180.0),
                                      doc="direction control: desired trunk heading, positive = left of the start heading")
    late_swing_horizon_s: float = field(0.0, range=(0.0, 0.3),
                                        doc="late swing that does not freeze (an extension, issue 10): once the swing "
                                            "outlasts its plan, re-plan to the current target with this remaining time "
                                            "(>= 0.03 s); 0 = off (as built: the command is 0 after the plan)")
    step_timing_min_s: float = field(0.0, range=(0.0, 0.5),
                                     doc="XcoM step timing (walker.supraspinal.step_timing, an extension, issue 10): early "
                                         "swing also ends after this time once the lateral XcoM leaves the band "
                                         "[step_timing_lo_m, step_timing_hi_m] around the stance ankle; 0 = off (as built)")
    step_timing_lo_m: float = field(-0.03, range=(-0.5, 0.5),
                                    doc="XcoM step timing: lower bound of ξ (XcoM from the stance ankle toward the swing side)")
    step_timing_hi_m: float = field(0.2, range=(-0.5, 0.5), doc="XcoM step timing: upper bound of ξ")
    balance_frame: str = field("hips", choices=BALANCE_FRAMES,
                               doc="frame of the foot-placement law's d and v (walker.sensors.balance_frame; an extension): "
                                   "hips = the hip line's heading frame (as built, MODEL_SPEC §2.10), com_velocity = the "
                                   "direction of the low-pass-filtered trunk-COM velocity, filtered_hips = the low-pass-filtered "
                                   "hip line, limited_hips = the hips' frame within +-balance_frame_max_yaw_deg of the filtered "
                                   "COM-velocity direction, held at that bound beyond")
    balance_frame_tau_s: float = field(DEFAULT_FRAME_TAU, range=FRAME_TAU_RANGE,
                                       doc="time constant of the balance frame's reference filter (unused with hips)")
    balance_frame_max_yaw_deg: float = field(DEFAULT_MAX_YAW_DEG, range=MAX_YAW_RANGE_DEG,
                                             doc="limited_hips: the hips' yaw against the travel direction up to which "
                                                 "the frame is the hips'")
    foot_friction: float = field(0.0, range=(0.0, FOOT_FRICTION_RANGE[1]),
                                 doc="foot-ground friction coefficient of Drake's discrete solvers (a body option beyond the "
                                     "spec: walker.body.plant.ground_proximity_properties); 0 = as built, the spec's "
                                     "mu_d = 0.8 (its static peak mu_s = 0.9 is not modelled by the discrete solvers)")
    params: ControllerParams = field(ControllerParams())

    def check(self):
        if 0.0 < self.foot_friction < FOOT_FRICTION_RANGE[0]:
            raise ScenarioError(f"foot_friction = {self.foot_friction} is out of range: allowed 0 (as built) or "
                                f"[{FOOT_FRICTION_RANGE[0]}, {FOOT_FRICTION_RANGE[1]}]")
        check_contact_solver(self.contact_solver)
        if 0.0 < self.late_swing_horizon_s < FREEZE_BELOW:
            raise ScenarioError(f"late_swing_horizon_s = {self.late_swing_horizon_s} is out of range: allowed 0 (off) or "
                                f"[{FREEZE_BELOW:g}, 0.3] s")
        if self.step_timing_min_s and not 0.05 <= self.step_timing_min_s < 0.6 * self.step_duration_s:
            raise ScenarioError(f"step_timing_min_s = {self.step_timing_min_s} is out of range: allowed 0 (off) or "
                                f"[0.05, {0.6 * self.step_duration_s:g}) s (below the early swing, 0.6 step_duration_s)")
        if not self.step_timing_lo_m < self.step_timing_hi_m:
            raise ScenarioError(f"step_timing_lo_m = {self.step_timing_lo_m} must be below step_timing_hi_m = "
                                f"{self.step_timing_hi_m}")
        if self.controller == "fused" and self.force_distribution in ("nnls", "min_stimulation"):
            raise ScenarioError(f"force_distribution = {self.force_distribution} needs controller = block_diagram (the fused "
                                "controller compiles the pseudo-inverse only); allowed with controller = fused: as_built, paper")
        if self.force_distribution_iterations and self.force_distribution == "nnls":
            raise ScenarioError("force_distribution_iterations applies to the pseudo-inverse methods, not to "
                                "force_distribution = nnls")
        r = self.log_period_s / self.period_s
        if abs(r - round(r)) > 1e-9 or round(r) < 1:
            raise ScenarioError(f"log_period_s = {self.log_period_s} must be a whole multiple of period_s = {self.period_s} "
                                f"(the logs sample the held outputs of the discrete blocks)")


#: named parameter sets for ``walker walk --params NAME``
PARAM_SETS = {"authors": None, "drake": DATA_DIR / "params_drake.yaml", "drake-no-ds": DATA_DIR / "params_drake_no_ds.yaml",
              "drake-theta0": DATA_DIR / "params_drake_theta0.yaml", "drake-cmaes": DATA_DIR / "params_drake_cmaes.yaml"}
DEFAULT_PARAM_SET = "drake"


#: scenario fields that belong to a controller parameter set besides the 53 of ``params``
CONTROLLER_FIELDS = ("step_duration_s", "double_support_s")


def load_params_file(path) -> dict:
    """Overrides of a parameter set, as dotted scenario keys (``{"params.theta0": -0.14, ...}``).

    ``path`` is a set name of :data:`PARAM_SETS` (``authors`` = the published 53 values
    unchanged; the others are files in ``walker/model/data/``), a full scenario (e.g. ``best.yaml``
    of ``walker tune``: its ``params`` and :data:`CONTROLLER_FIELDS` are taken), or a mapping
    with a ``params`` mapping and optional :data:`CONTROLLER_FIELDS`, or a flat mapping of
    the 53 names.
    """
    if str(path) in PARAM_SETS:
        path = PARAM_SETS[str(path)]
        if path is None:
            return {}
    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping of parameter names")
    nested = "params" in data  # a scenario-like file, else a flat mapping of names
    params = dict(data["params"] if nested else data)
    source = data if nested else params  # where the controller fields sit
    extra = {k: source.pop(k) for k in CONTROLLER_FIELDS if k in source}
    unknown = sorted(set(params) - set(PARAM_NAMES))
    if unknown:
        raise ScenarioError(f"{path}: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(PARAM_NAMES)} "
                            f"and {', '.join(CONTROLLER_FIELDS)}")
    return {**{f"params.{k}": v for k, v in params.items()}, **extra}


def walk_scenario(params=DEFAULT_PARAM_SET, *overrides: str, **fields) -> WalkScenario:
    """The scenario of ``walker walk --params PARAMS --set KEY=VALUE ...``: the parameter set ``params``
    (a name of :data:`PARAM_SETS` or a file, :func:`load_params_file`), then ``overrides``
    (``"key=value"``, dotted keys for nested fields, e.g. ``"params.theta0=-0.15"``), then ``fields``
    (top-level fields by name, e.g. ``duration_s=2.0``). Validated: a bad key or value is a
    :class:`walker.model.scenario.ScenarioError` naming it and its allowed range."""
    items = [(k, float(v)) for k, v in load_params_file(params).items()] + list(overrides) + list(fields.items())
    return load_scenario(WalkScenario, None, items)


# ------------------------------------------------------------------------ simulation
def build_options(scn: WalkScenario) -> dict:
    """The keyword arguments of :func:`walker.diagrams.build_walker` (and
    :func:`walker.fused.build_fused_walker`) that ``scn`` sets: ``build_walker(**build_options(scn))``
    is the diagram of ``walker walk`` (every scenario field that shapes it)."""
    return dict(period=scn.period_s, contact_solver=scn.contact_solver, muscle_substeps=scn.muscle_substeps or None,
                force_distribution=scn.force_distribution, params=params_vector(scn.params), log_period=scn.log_period_s,
                state_estimate_start=scn.state_estimate_start, step_duration=scn.step_duration_s,
                double_support=scn.double_support_s, ground=scn.ground,
                distribution_iterations=scn.force_distribution_iterations or None, heading_offset=scn.heading_offset_rad,
                heading_band=float(np.radians(scn.heading_band_deg)), heading_target=float(np.radians(scn.heading_target_deg)),
                late_swing_horizon=scn.late_swing_horizon_s, step_timing_min=scn.step_timing_min_s,
                step_timing_band=(scn.step_timing_lo_m, scn.step_timing_hi_m), heading_law=scn.heading_law,
                heading_gain=scn.heading_gain, heading_rate_gain=scn.heading_rate_gain, heading_rate_tau=scn.heading_rate_tau_s,
                balance_frame=scn.balance_frame, balance_frame_tau=scn.balance_frame_tau_s,
                balance_frame_max_yaw_deg=scn.balance_frame_max_yaw_deg,
                foot_friction=scn.foot_friction or None)


def initial_options(scn: WalkScenario) -> dict:
    """The keyword arguments of the diagram's ``initialize(context, ...)`` that ``scn`` sets (its initial state)."""
    return dict(reflex_filters=scn.reflex_filters, forward_speed=scn.initial_speed_m_s, udot_start=scn.reflex_udot_start)


def make_simulator(scn: WalkScenario, push: bool = False, *, obstacle_override=None, obstacles=()):
    """``(WalkerDiagram or FusedWalkerDiagram, Simulator)`` of ``scn``, built (``scn.controller``) and
    initialised (every scenario field that shapes the diagram or its initial state is applied here,
    for :func:`simulate_walk` and the benchmark alike: :func:`build_options`, :func:`initial_options`).
    ``push``: with a trunk push source (:mod:`walker.body.perturbation`, the diagram's ``push``).
    ``obstacle_override``, ``obstacles``: the diagram's (:func:`walker.diagrams.build_walker`;
    :mod:`walker.studies.obstacle`)."""
    build = build_fused_walker if scn.controller == "fused" else build_walker
    extra = {} if obstacle_override is None and not obstacles else dict(obstacle_override=obstacle_override,
                                                                        obstacles=tuple(obstacles))
    wd = build(**build_options(scn), push=push, **extra)
    sim = Simulator(wd.diagram)
    wd.initialize(sim.get_mutable_context(), **initial_options(scn))
    sim.Initialize()
    return wd, sim


#: half the side of the spec's 400 × 400 m ground brick (MODEL_SPEC §2.1) [m]
GROUND_HALF_EXTENT_M = 0.5 * float(min(raw()["contact"]["ground_brick_m"][0], raw()["contact"]["ground_brick_m"][2]))
#: a walk stops (without a fall) when the trunk comes this close to the ground's edge [m]
EDGE_MARGIN_M = 2.0


@dataclass(frozen=True)
class WalkResult:
    """What :func:`simulate_walk` returns; the contract the tuner relies on.

    The logs are sampled every ``log_period_s`` (rows = samples ``t``): ``plant_state`` (T, nq + nv),
    ``contact`` (T, 2) [left, right] ∈ {0, 1}, ``fsm_state`` (T, 1), ``stimulation`` and
    ``muscle_force`` (T, 22), ``body_sensors`` (T, 13, slots of :mod:`walker.sensors.layout`),
    ``target`` (T, 24), ``desired_acceleration`` (T, 8). A field the producer did not fill is
    ``None`` (unit tests of the cost build partial results).
    """

    #: a stop condition of MODEL_SPEC §2.8 fired, or the simulation diverged
    fell: bool = False
    #: time of the fall [s] (the step at which it was detected), or None
    fall_time_s: float | None = None
    #: why it fell (the stop condition, or Drake's divergence message)
    fall_reason: str | None = None
    #: why the walk ended early without a fall (with ``ground = brick`` the trunk came within
    #: EDGE_MARGIN_M of the edge of the spec's ground, ~160 s at 1.25 m/s; the default half-space
    #: has no edge), or None
    stop_reason: str | None = None
    #: simulated time [s]
    duration_s: float | None = None
    #: wall-clock time of the simulation [s]
    wall_s: float | None = None
    #: horizontal distance of the trunk COM from its start [m] (the paper's x_fall when fallen; the
    #: last finite state's if the run diverged)
    distance_m: float = 0.0
    log_period_s: float = 1e-3
    t: np.ndarray | None = None
    plant_state: np.ndarray | None = None
    contact: np.ndarray | None = None
    fsm_state: np.ndarray | None = None
    stimulation: np.ndarray | None = None
    muscle_force: np.ndarray | None = None
    body_sensors: np.ndarray | None = None
    target: np.ndarray | None = None
    desired_acceleration: np.ndarray | None = None
    #: slots of the 8 joint angles (Geyer convention, :data:`walker.model.params.JOINT_NAMES`) in
    #: ``plant_state``, and the first slot of the trunk's free-body positions [qw qx qy qz x y z]
    q_joint_index: np.ndarray | None = None
    trunk_positions_start: int | None = None
    #: left heel strikes (:func:`walker.studies.gait_analysis.heel_strike_indices`) [s] and the
    #: markers there ((k, 7, 3): Ball_R, ankle_R, hip_R, trunk COM, hip_L, Ball_L, ankle_L, model axes)
    left_heel_strike_times_s: np.ndarray | None = None
    markers_at_left_heel_strikes: np.ndarray | None = None

    @property
    def joint_angles(self) -> np.ndarray:
        """(T, 8) joint angles [rad, Geyer convention]."""
        return self.plant_state[:, self.q_joint_index]

    @property
    def trunk_position(self) -> np.ndarray:
        """(T, 3) trunk COM [m], model axes (from Drake's world: x forward, y left, z up)."""
        iq = self.trunk_positions_start
        x = self.plant_state
        return np.column_stack([x[:, iq + 4], x[:, iq + 6], -x[:, iq + 5]])


def simulate_walk(scn: WalkScenario, progress=None, chunk: float = 0.05) -> WalkResult:
    """Run the walking diagram of ``scn`` and return its :class:`WalkResult`.

    The stop conditions of MODEL_SPEC §2.8, the edge of the ground and a non-finite trunk
    position are checked after every step (a simulator monitor): a fall ends the run at the step
    it happens. A Drake divergence error ends the run as a fall with its message; any other error
    propagates. ``progress(t, t_end)`` is called every ``chunk`` seconds.
    """
    wd, sim = make_simulator(scn)
    return walk_simulator(scn, wd, sim, progress, chunk)


def walk_simulator(scn: WalkScenario, wd, sim, progress=None, chunk: float = 0.05) -> WalkResult:
    """:func:`simulate_walk` on a diagram and simulator made by :func:`make_simulator` (``scn``'s, at
    t = 0; e.g. one with a push source that keeps walking afterwards, :class:`walker.studies.push.PushTrials`)."""
    ctx = sim.get_mutable_context()
    p0 = wd.body.trunk_position(wd.plant.GetMyContextFromRoot(ctx))
    last = {"p": p0}
    chain, q_index, (left_foot, right_foot) = wd.body.chain_constants(), np.asarray(wd.body.q_joint_index), FOOT_ROWS

    def check(root_context):
        # every step: the stop conditions of §2.8 on the compiled kinematics of the plant state
        # (a tenth of the cost of Drake's frame queries from Python); x_fall is where the trunk
        # was at the last step that found the model still up
        x = wd.plant.GetPositionsAndVelocities(wd.plant.GetMyContextFromRoot(root_context))
        R, p, _, _ = chain_kinematics(x, *chain)
        p_now = world_to_model(p[0])
        if not np.all(np.isfinite(p_now)):
            return f"simulation diverged at t = {root_context.get_time():.3f} s: non-finite trunk position"
        reason = failure_reason(p_now, world_to_model(p[left_foot]),
                                world_to_model(p[right_foot] + R[right_foot] @ FOOT_COM), x[q_index])
        if reason is None:
            last["p"] = p_now
            edge = max(abs(p_now[0]), abs(p_now[2]))
            if scn.ground == "brick" and edge > GROUND_HALF_EXTENT_M - EDGE_MARGIN_M:
                last["edge"] = (f"reached the edge of the ground at t = {root_context.get_time():.2f} s: trunk {edge:.1f} m "
                                f"from the origin, the {2 * GROUND_HALF_EXTENT_M:g} m ground brick of MODEL_SPEC §2.1 ends at "
                                f"{GROUND_HALF_EXTENT_M:g} m")
                return last["edge"]
        return reason

    wall0 = _time.perf_counter()
    reason = advance_monitored(sim, scn.duration_s, check, progress, chunk)
    wall = _time.perf_counter() - wall0
    logs = {name: lg.FindLog(ctx).data().T.copy() for name, lg in wd.loggers.items()}
    t = wd.loggers["plant_state"].FindLog(ctx).sample_times().copy()
    t_end = float(ctx.get_time())
    if reason is not None:
        # a stop inside a chunk also logs the state it stopped on (Drake publishes at the end of
        # that step), a stop at a chunk's end does not: keep only the samples before the stop
        keep = t < t_end - 1e-9
        t, logs = t[keep], {name: v[keep] for name, v in logs.items()}
    stop_reason = last.get("edge")  # the walk ended without a fall
    fell = reason is not None and stop_reason is None
    p_last = last["p"] if fell else wd.body.trunk_position(wd.plant.GetMyContextFromRoot(ctx))
    left = heel_strike_indices(logs["contact"][:, 0], scn.log_period_s)
    return WalkResult(
        fell=fell, fall_time_s=t_end if fell else None, fall_reason=None if stop_reason else reason, stop_reason=stop_reason,
        duration_s=t_end, wall_s=wall, distance_m=float(np.hypot(p_last[0] - p0[0], p_last[2] - p0[2])),
        log_period_s=scn.log_period_s, t=t, **logs, q_joint_index=np.asarray(wd.body.q_joint_index),
        trunk_positions_start=int(wd.body.trunk.floating_positions_start()), left_heel_strike_times_s=t[left],
        markers_at_left_heel_strikes=markers_at(wd.body, logs["plant_state"], left),
    )


# ------------------------------------------------------------------------ outputs
def reference_comparison(gait: dict) -> dict:
    """``{reference: {"nrmse": {joint: …}, "within_2sd": {joint: …}}}`` of the model's mean cycle against
    every shipped human reference; ``within_2sd`` is the fraction of the 101 cycle points at which the
    model mean lies inside the human mean ± 2 SD (``None`` for a mean-only reference or a missing joint)."""
    gc = gait.get("gait_cycle")
    if gc is None:
        return {name: None for name in REFERENCES}
    out = {}
    for name in REFERENCES:
        ref = human_reference(name)
        within = {}
        for k in CLINICAL:
            if k in ref.sd:
                d = np.abs(gc[k][0] - ref.mean[k])
                within[k] = float(np.mean(d <= 2.0 * ref.sd[k]))
            else:
                within[k] = None
        out[name] = {"nrmse": joint_nrmse({k: gc[k][0] for k in CLINICAL}, ref), "within_2sd": within}
    return out


def write_mot(path, t, angles: dict):
    """OpenSim motion file of clinical joint angles (degrees) of both legs."""
    names = list(angles)
    data = np.column_stack([t] + [angles[n] for n in names])
    with open(path, "w") as f:
        f.write(f"walker_joint_angles\nversion=1\nnRows={len(t)}\nnColumns={len(names) + 1}\ninDegrees=yes\nendheader\n")
        f.write("time\t" + "\t".join(names) + "\n")
        np.savetxt(f, data, delimiter="\t", fmt="%.6f")


def run_walk(scn: WalkScenario, out_dir, *, replay: bool = True, quiet: bool = False) -> dict:
    """Simulate, analyse and write every output of ``walker walk`` into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    res = simulate_walk(scn, progress=None if quiet else progress_printer("walk"))
    if res.fell and not quiet:
        sys.stderr.write(f"\nfell at t = {res.fall_time_s:.3f} s: {res.fall_reason}\n")
    if res.stop_reason and not quiet:
        sys.stderr.write(f"\nstopped: {res.stop_reason}\n")
    gait = analyse_gait(res, min(scn.steady_after_s, 0.5 * res.duration_s), reference=scn.human_reference)
    ref = human_reference(scn.human_reference)
    summary = {
        "fell": res.fell, "fall_time_s": res.fall_time_s, "fall_reason": res.fall_reason,
        "stop_reason": res.stop_reason,
        "duration_s": res.duration_s, "distance_m": res.distance_m,
        **{k: gait[k] for k in ("speed_m_s", "cadence_steps_per_min", "step_length_m", "step_width_m", "stance_fraction",
                                "double_support_fraction", "n_steps", "joint_rmse_normalized", "n_cycles", "steady_after_s")},
        "human_reference": {"name": ref.name, "citation": ref.citation},
        "joint_rmse_normalized_by_reference": reference_comparison(gait),
        "human": {k: {"mean": m, "sd": sd} for k, (m, sd) in HUMAN.items()}, "paper": PAPER,
        "wall_s": res.wall_s, "realtime_factor": res.duration_s / max(res.wall_s, 1e-9),
    }
    summary["human_range"] = human_range_check(summary)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    t, x = res.t, res.plant_state
    q8 = res.joint_angles
    gc = gait["gait_cycle"]
    if gc is not None:
        cols = ["percent"] + [f"{k}_deg_{s}" for k in CLINICAL for s in ("mean", "sd")]
        table = np.column_stack([gc["percent"]] + [c for k in CLINICAL for c in gc[k]])
        np.savetxt(out / "gait_cycle.csv", table, delimiter=",", header=",".join(cols), comments="", fmt="%.5f")
        plots.gait_cycle(out / "gait_cycle.png", gc, ref, summary)
    np.savez_compressed(out / "timeseries.npz", t=t, plant_state=x, q=q8, contact=res.contact, fsm_state=res.fsm_state,
                        stimulation=res.stimulation, muscle_force=res.muscle_force, body_sensors=res.body_sensors,
                        muscle_names=np.array(MUSCLE_NAMES))
    ang = {f"{k}_{leg[0]}": v for leg in LEGS for k, v in clinical_angles(q8, leg).items()}
    iq = res.trunk_positions_start
    p_T = res.trunk_position
    header = ["t", "trunk_x", "trunk_y", "trunk_z", "contact_left", "contact_right"] + list(ang)
    np.savetxt(out / "timeseries.csv", np.column_stack([t, p_T, res.contact] + list(ang.values())), delimiter=",",
               header=",".join(header), comments="", fmt="%.6g")
    write_mot(out / "joint_angles.mot", t, ang)
    plots.walking_timeseries(out / "timeseries.png", t, p_T, res.contact, ang, summary)
    if replay:
        write_replay(out / "replay.html", t, q8, fixed_trunk=False, trunk_poses=x[:, iq : iq + 7], fps=scn.replay_fps)
    return summary
