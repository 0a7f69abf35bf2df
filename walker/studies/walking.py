"""Steady 3-D walking (paper Fig. 2): run, detect gait events, compare with human data.

``walker walk`` runs :func:`simulate_walk` from the mid-stride initial state of
MODEL_SPEC §2.9 (1.3 m/s) with the authors' 53 optimised parameters (§4.3) unless a
parameter file says otherwise, stops cleanly on the failure conditions of §2.8 ("fell at
t = … s: trunk height below 1 m"), and writes the gait analysis of :func:`analyse_gait`.

Joint angles are reported in the clinical convention (flexion, adduction, dorsiflexion
positive): hip flexion = 180° − qHP, hip adduction = −qHR, knee flexion = 180° − qK,
ankle dorsiflexion = 90° − qA (MODEL_SPEC App. C, with hip roll abduction-positive).

Joint RMSE against the human reference (``walker/data/human_gait_kinematics.csv``, the
MyoAssist mean curves, Apache-2.0) is normalised by the human range of motion over the
cycle: ``nRMSE = RMSE(model mean cycle − human) / (max − min of the human curve)``. The
shipped reference has no hip adduction curve, so that entry is ``null``.
"""
import dataclasses
import json
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..reporting import advance_in_chunks, jsonable, progress_printer
from ..params import DATA_DIR, LEGS, raw, reflex_parameters
from ..scenario import ScenarioError, field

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

_PNAMES = [p["name"] for p in raw()["reflex_params"]]
_PVALUES = reflex_parameters()


def _param_range(name: str, v: float):
    if name in ("swk_early", "swk_late"):
        return (0.5, 3.3)
    if name in ("swh_early", "swh_late"):
        return (-1.2, 1.2)
    if name == "theta0":
        return (-0.5, 0.2)
    if name.startswith(("cd_", "cv_")):
        return (0.0, 1.0)  # balance gains; the paper's late lateral c_d = 0.30 lies inside
    lo, hi = sorted((0.0, 10.0 * v))
    return (lo, hi if hi > lo else 1.0)


#: The 53 controller parameters p1..p53 of MODEL_SPEC §4.3 as a typed dataclass (field = spec name).
ControllerParams = dataclasses.make_dataclass(
    "ControllerParams",
    [(n, float, field(float(v), range=_param_range(n, float(v)), doc=f"p{i + 1}")) for i, (n, v) in enumerate(zip(_PNAMES, _PVALUES))],
)
ControllerParams.__doc__ = "The authors' 53 optimised parameters (MODEL_SPEC §4.3), named as in flexiblewalker_params.json."
ControllerParams.__module__ = __name__  # so that scenarios pickle (make_dataclass would say "types")

#: parameter groups for tuning (MODEL_SPEC §4.3 "group" column, merged)
PARAM_GROUPS = {
    "basis": _PNAMES[0:9],
    "stance_reflexes": _PNAMES[9:26] + _PNAMES[35:40],
    "lateral": _PNAMES[26:35],
    "theta0": [_PNAMES[40]],
    "balance": _PNAMES[41:49],
    "targets": _PNAMES[49:53],
}


def params_vector(p) -> np.ndarray:
    """p1..p53 as an array (``p[i-1]`` is p_i)."""
    return np.array([getattr(p, n) for n in _PNAMES])


@dataclass
class WalkScenario:
    """Scenario of a walking run (every field bounded)."""

    duration_s: float = field(20.0, range=(0.01, 7200.0), doc="simulated time")
    period_s: float = field(1e-3, range=(5e-4, 2e-3), doc="plant and block period")
    contact_solver: str = field("tamsi", choices=("tamsi", "sap", "similar", "lagged"))
    force_distribution: str = field("as_built", choices=("as_built", "paper", "nnls"))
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
    params: ControllerParams = field(ControllerParams())

    def check(self):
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
    unchanged; the others are files in ``walker/data/``), a full scenario (e.g. ``best.yaml``
    of ``walker tune``: its ``params`` and :data:`CONTROLLER_FIELDS` are taken), or a mapping
    with a ``params`` mapping and optional :data:`CONTROLLER_FIELDS`, or a flat mapping of
    the 53 names.
    """
    import yaml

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
    unknown = sorted(set(params) - set(_PNAMES))
    if unknown:
        raise ScenarioError(f"{path}: unknown parameter(s) {', '.join(unknown)}; known: {', '.join(_PNAMES)} "
                            f"and {', '.join(CONTROLLER_FIELDS)}")
    return {**{f"params.{k}": v for k, v in params.items()}, **extra}


# ------------------------------------------------------------------------ simulation
def make_simulator(scn: WalkScenario):
    """``(WalkerDiagram, Simulator)`` of ``scn``, built and initialised (every scenario field that
    shapes the diagram or its initial state is applied here, for :func:`simulate_walk` and the
    benchmark alike)."""
    from pydrake.systems.analysis import Simulator

    from ..diagrams import build_walker

    wd = build_walker(period=scn.period_s, contact_solver=scn.contact_solver, muscle_substeps=scn.muscle_substeps or None,
                      force_distribution=scn.force_distribution, params=params_vector(scn.params), log_period=scn.log_period_s,
                      state_estimate_start=scn.state_estimate_start, step_duration=scn.step_duration_s,
                      double_support=scn.double_support_s)
    sim = Simulator(wd.diagram)
    wd.initialize(sim.get_mutable_context(), reflex_filters=scn.reflex_filters, forward_speed=scn.initial_speed_m_s)
    sim.Initialize()
    return wd, sim


#: half the side of the spec's 400 × 400 m ground brick (MODEL_SPEC §2.1) [m]
GROUND_HALF_EXTENT_M = 0.5 * float(min(raw()["contact"]["ground_brick_m"][0], raw()["contact"]["ground_brick_m"][2]))
#: a walk stops (without a fall) when the trunk comes this close to the ground's edge [m]
EDGE_MARGIN_M = 2.0


def simulate_walk(scn: WalkScenario, progress=None, chunk: float = 0.05) -> dict:
    """Run the walking diagram; the contract the tuner relies on.

    Returns a dict with ``fell`` (bool), ``fall_time_s`` (None or s), ``fall_reason``,
    ``stop_reason`` (None, or why the walk ended early without a fall: the trunk came within
    :data:`EDGE_MARGIN_M` of the edge of the spec's ground, ~160 s at 1.25 m/s),
    ``distance_m`` (horizontal distance of the trunk COM from its start, the paper's
    x_fall when fallen), ``markers_at_left_heel_strikes`` ((k, 7, 3): Ball_R, ankle_R,
    hip_R, trunk COM, hip_L, Ball_L, ankle_L, model axes), the logs (``t``,
    ``plant_state``, ``contact``, ``left_heel_strike_times_s``, ``fsm_state``, ``stimulation``, ``muscle_force``,
    ``body_sensors``, ``target``, ``desired_acceleration``) and ``wall_s``.
    A simulation error (NaN) ends the run as a fall with its message.
    """
    wd, sim = make_simulator(scn)
    ctx = sim.get_mutable_context()
    pc = wd.plant.GetMyContextFromRoot(ctx)
    p0 = wd.body.trunk_position(pc)
    last = {"p": p0}

    def check(t):
        # x_fall is where the trunk was at the last check that found the model still up: a state
        # that diverges within one chunk can be finite but absurd (1e30 m) before it turns NaN
        reason = wd.body.failure_reason(pc)
        p_now = wd.body.trunk_position(pc)
        if reason is None and np.all(np.isfinite(p_now)):
            last["p"] = p_now
            edge = max(abs(p_now[0]), abs(p_now[2]))
            if edge > GROUND_HALF_EXTENT_M - EDGE_MARGIN_M:
                last["edge"] = (f"reached the edge of the ground at t = {t:.2f} s: trunk {edge:.1f} m from the origin, "
                                f"the {2 * GROUND_HALF_EXTENT_M:g} m ground brick of MODEL_SPEC §2.1 ends at {GROUND_HALF_EXTENT_M:g} m")
                return last["edge"]
        return reason

    wall0 = _time.perf_counter()
    reason = advance_in_chunks(sim, scn.duration_s, chunk, check, progress)
    p_last = last["p"]
    wall = _time.perf_counter() - wall0
    out = {name: lg.FindLog(ctx).data().T.copy() for name, lg in wd.loggers.items()}
    out["t"] = wd.loggers["plant_state"].FindLog(ctx).sample_times().copy()
    t_end = float(ctx.get_time())
    stop_reason = last.get("edge")  # the walk ended without a fall
    fell = reason is not None and stop_reason is None
    reason = None if stop_reason else reason
    # a run that ends in NaN reports the distance of its last finite state
    dist = float(np.hypot(p_last[0] - p0[0], p_last[2] - p0[2]))
    out.update(
        fell=fell, fall_time_s=t_end if fell else None, fall_reason=reason, stop_reason=stop_reason, duration_s=t_end,
        wall_s=wall, distance_m=dist, body=wd.body,
    )
    out["log_period_s"] = scn.log_period_s
    left = heel_strike_indices(out["contact"][:, 0], scn.log_period_s)
    out["left_heel_strike_times_s"] = out["t"][left]
    out["markers_at_left_heel_strikes"] = markers_at(wd.body, out["plant_state"], left)
    return out


def heel_strikes(flag: np.ndarray, min_off_samples: int = 1) -> np.ndarray:
    """Sample indices of the heel strikes: rising edges of a contact flag that follow at
    least ``min_off_samples`` samples without contact (so a foot bouncing at touch-down,
    a lift of a few ms, is one strike, not two). The state machine itself sees the raw flag."""
    f = np.asarray(flag) > 0.5
    rise = np.flatnonzero(f[1:] & ~f[:-1]) + 1
    if min_off_samples <= 1 or len(rise) == 0:
        return rise
    fall = np.flatnonzero(~f[1:] & f[:-1]) + 1
    keep = []
    for r in rise:
        prev_fall = fall[fall < r]
        if len(prev_fall) == 0 or r - prev_fall[-1] >= min_off_samples or not keep and r == rise[0]:
            keep.append(r)
    return np.array(keep, int)


#: a foot must be off the ground this long before a new contact counts as a heel strike [s]
MIN_SWING_S = 0.1


def heel_strike_indices(contact_col, log_period: float) -> np.ndarray:
    """Heel strikes of one foot's logged contact flag, debounced by :data:`MIN_SWING_S` (the one
    gait-event rule of the project: gait analysis, tuning markers and the tracking cost use it)."""
    return heel_strikes(contact_col, max(int(round(MIN_SWING_S / log_period)), 1))


_BALL = np.asarray(raw()["body"]["foot"]["marker_ball_in_frame_m"], float)


def markers_at(body, states: np.ndarray, idx) -> np.ndarray:
    """(k, 7, 3) marker positions [Ball_R, ankle_R, hip_R, trunk COM, hip_L, Ball_L, ankle_L] (MODEL_SPEC §7.4)."""
    ctx = body.plant.CreateDefaultContext()
    nq = body.plant.num_positions()
    out = np.zeros((len(idx), 7, 3))
    for k, i in enumerate(idx):
        body.plant.SetPositions(ctx, states[i, :nq])
        kin = body.forward_kinematics(ctx)
        ball = [body._points_model(ctx, body.foot_frames[leg], _BALL[None])[0] for leg in LEGS]
        out[k] = [ball[1], kin.p_ankle[1], kin.p_hip[1], kin.p_trunk, kin.p_hip[0], ball[0], kin.p_ankle[0]]
    return out


# ------------------------------------------------------------------------ analysis
def clinical_angles(q8: np.ndarray, leg: str = "left") -> dict:
    """Clinical joint angles [deg] of one leg from Geyer-convention q (n, 8)."""
    i = 0 if leg == "left" else 4
    return {
        "hip_flexion": np.degrees(np.pi - q8[:, i]),
        "hip_adduction": np.degrees(-q8[:, i + 1]),
        "knee_flexion": np.degrees(np.pi - q8[:, i + 2]),
        "ankle_dorsiflexion": np.degrees(np.pi / 2 - q8[:, i + 3]),
    }


CLINICAL = ("hip_flexion", "hip_adduction", "knee_flexion", "ankle_dorsiflexion")


def human_reference() -> dict:
    """Human mean curves over the gait cycle (101 points, 0..100 %), clinical convention [deg].

    Source: ``walker/data/human_gait_kinematics.csv`` (MyoAssist reference, Apache-2.0; 100 rows
    0..99 % in the Geyer convention: trunk, hip, knee, ankle, other leg); the cycle is closed by
    appending the first row at 100 %.
    """
    d = np.loadtxt(DATA_DIR / "human_gait_kinematics.csv", delimiter=",")
    d = np.vstack([d, d[:1]])
    return {
        "hip_flexion": np.degrees(np.pi - d[:, 1]),
        "knee_flexion": np.degrees(np.pi - d[:, 2]),
        "ankle_dorsiflexion": np.degrees(np.pi / 2 - d[:, 3]),
    }


def analyse_gait(res: dict, steady_after: float) -> dict:
    """Spatio-temporal measures, gait cycles and joint nRMSE against the human reference."""
    t, x = res["t"], res["plant_state"]
    body = res["body"]
    q8 = x[:, body.q_joint_index]
    contact = res["contact"]
    hs = {leg: heel_strike_indices(contact[:, k], res["log_period_s"]) for k, leg in enumerate(LEGS)}
    steady = {leg: v[t[v] >= steady_after] for leg, v in hs.items()}
    out = {"n_steps": int(len(hs["left"]) + len(hs["right"])), "steady_after_s": steady_after}
    all_hs = np.sort(np.concatenate([steady["left"], steady["right"]]))
    # trunk COM in model axes from the floating base state (Drake world: x fwd, y left, z up)
    iq = body.trunk.floating_positions_start()
    p_T = np.column_stack([x[:, iq + 4], x[:, iq + 6], -x[:, iq + 5]])
    if len(all_hs) >= 3 and len(steady["left"]) >= 2:
        t0, t1 = t[all_hs[0]], t[all_hs[-1]]
        d = p_T[all_hs[-1]] - p_T[all_hs[0]]
        out["speed_m_s"] = float(np.hypot(d[0], d[2]) / (t1 - t0))
        out["cadence_steps_per_min"] = float(60.0 * (len(all_hs) - 1) / (t1 - t0))
        ank = markers_at(body, x, all_hs)[:, [1, 6], :]  # ankle R, ankle L
        left_set = set(steady["left"])
        heading = d[[0, 2]] / max(np.hypot(d[0], d[2]), 1e-9)
        lengths, widths = [], []
        for k in range(1, len(all_hs)):
            # the leg that struck now is the one whose ankle is further ahead
            a, b = ank[k], ank[k - 1]
            strike_left = all_hs[k] in left_set
            front = a[1] if strike_left else a[0]
            back = a[0] if strike_left else a[1]
            dv = (front - back)[[0, 2]]
            lengths.append(float(dv @ heading))
            widths.append(float(abs(dv[0] * -heading[1] + dv[1] * heading[0])))
        out["step_length_m"] = float(np.mean(lengths))
        out["step_width_m"] = float(np.mean(widths))
        L = steady["left"]
        fr = []
        for a, b in zip(L[:-1], L[1:]):
            fr.append(float(np.mean(contact[a:b, 0] > 0.5)))
        out["stance_fraction"] = float(np.mean(fr))
        both = (contact[:, 0] > 0.5) & (contact[:, 1] > 0.5)
        out["double_support_fraction"] = float(np.mean([np.mean(both[a:b]) for a, b in zip(L[:-1], L[1:])]))
        ang = clinical_angles(q8, "left")
        cycles = {k: [] for k in CLINICAL}
        pct = np.linspace(0, 100, 101)
        for a, b in zip(L[:-1], L[1:]):
            tt = np.linspace(t[a], t[b], 101)
            for k in CLINICAL:
                cycles[k].append(np.interp(tt, t[a : b + 1], ang[k][a : b + 1]))
        out["gait_cycle"] = {"percent": pct, **{k: (np.mean(v, axis=0), np.std(v, axis=0)) for k, v in cycles.items()}}
        out["n_cycles"] = len(L) - 1
        hum = human_reference()
        nr = {}
        for k in CLINICAL:
            if k in hum:
                h = hum[k]
                nr[k] = float(np.sqrt(np.mean((out["gait_cycle"][k][0] - h) ** 2)) / (h.max() - h.min()))
            else:
                nr[k] = None
        out["joint_rmse_normalized"] = nr
    else:
        out.update(speed_m_s=None, cadence_steps_per_min=None, step_length_m=None, step_width_m=None, stance_fraction=None,
                   double_support_fraction=None,
                   joint_rmse_normalized={k: None for k in CLINICAL}, n_cycles=0, gait_cycle=None)
    return out


# ------------------------------------------------------------------------ outputs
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
    from .. import plots
    from ..params import MUSCLE_NAMES
    from ..scenario import dump_scenario

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    res = simulate_walk(scn, progress=None if quiet else progress_printer("walk"))
    if res["fell"] and not quiet:
        sys.stderr.write(f"\nfell at t = {res['fall_time_s']:.2f} s: {res['fall_reason']}\n")
    if res["stop_reason"] and not quiet:
        sys.stderr.write(f"\nstopped: {res['stop_reason']}\n")
    gait = analyse_gait(res, min(scn.steady_after_s, 0.5 * res["duration_s"]))
    summary = {
        "fell": res["fell"], "fall_time_s": res["fall_time_s"], "fall_reason": res["fall_reason"],
        "stop_reason": res["stop_reason"],
        "duration_s": res["duration_s"], "distance_m": res["distance_m"],
        **{k: gait[k] for k in ("speed_m_s", "cadence_steps_per_min", "step_length_m", "step_width_m", "stance_fraction",
                                "double_support_fraction", "n_steps", "joint_rmse_normalized", "n_cycles", "steady_after_s")},
        "human": {k: {"mean": m, "sd": sd} for k, (m, sd) in HUMAN.items()}, "paper": PAPER,
        "wall_s": res["wall_s"], "realtime_factor": res["duration_s"] / max(res["wall_s"], 1e-9),
    }
    summary["human_range"] = human_range_check(summary)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    t, x = res["t"], res["plant_state"]
    body = res["body"]
    q8 = x[:, body.q_joint_index]
    gc = gait["gait_cycle"]
    if gc is not None:
        cols = ["percent"] + [f"{k}_deg_{s}" for k in CLINICAL for s in ("mean", "sd")]
        table = np.column_stack([gc["percent"]] + [c for k in CLINICAL for c in gc[k]])
        np.savetxt(out / "gait_cycle.csv", table, delimiter=",", header=",".join(cols), comments="", fmt="%.5f")
        plots.gait_cycle(out / "gait_cycle.png", gc, human_reference(), summary)
    np.savez_compressed(out / "timeseries.npz", t=t, plant_state=x, q=q8, contact=res["contact"], fsm_state=res["fsm_state"],
                        stimulation=res["stimulation"], muscle_force=res["muscle_force"], body_sensors=res["body_sensors"],
                        muscle_names=np.array(MUSCLE_NAMES))
    ang = {f"{k}_{leg[0]}": v for leg in LEGS for k, v in clinical_angles(q8, leg).items()}
    iq = body.trunk.floating_positions_start()
    p_T = np.column_stack([x[:, iq + 4], x[:, iq + 6], -x[:, iq + 5]])
    header = ["t", "trunk_x", "trunk_y", "trunk_z", "contact_left", "contact_right"] + list(ang)
    np.savetxt(out / "timeseries.csv", np.column_stack([t, p_T, res["contact"]] + list(ang.values())), delimiter=",",
               header=",".join(header), comments="", fmt="%.6g")
    write_mot(out / "joint_angles.mot", t, ang)
    plots.walking_timeseries(out / "timeseries.png", t, p_T, res["contact"], ang, summary)
    if replay:
        from ..animation import write_replay

        write_replay(out / "replay.html", t, q8, fixed_trunk=False, trunk_poses=x[:, iq : iq + 7], fps=scn.replay_fps)
    return summary
