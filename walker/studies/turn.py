r"""Direction control (paper "Direction and speed control", Fig. 8; MODEL_SPEC §7.1).

``walker turn`` walks the model toward each desired trunk heading of ``targets_deg`` (default 0,
15, 30, 45°, positive = to the LEFT of the start heading; negative allowed), ``duration_s`` each
(paper 100 s), with the direction control of :mod:`walker.supraspinal.heading` switched on: a
constant offset ``walk.heading_offset_rad`` on the swing leg's hip-roll target while the trunk
heading is outside ``walk.heading_band_deg`` of the desired heading (``walk.heading_target_deg``
is set per run). The paper's model "approximately turns to the target orientation after about
20 m walking", and its 15° and 30° walks turned away again at about 16 m; the aim here is to
reach and hold. ``walk.heading_law`` chooses the law: ``band`` (the paper's on/off offset, as
built) or ``proportional`` (an offset proportional to the heading error with damping on the turn
rate, saturated at ``walk.heading_offset_rad``: ``walk.heading_gain``, ``walk.heading_rate_gain``,
``walk.heading_rate_tau_s``; :mod:`walker.supraspinal.heading`).

Definitions (:func:`heading_measures`)
--------------------------------------
* **trunk heading** ψ(t): yaw of the trunk about the vertical, positive = left (the trunk's
  lateral axis, the sensed ``euler_y`` of MODEL_SPEC §2.10 computed from the plant state, without
  the sensor's 10-ms filter), sampled every ``sample_s``;
* **stride heading**: ψ averaged over each stride (left heel strike to left heel strike), which
  removes the trunk's own yaw swing within the gait cycle;
* **reached** at the end of the first stride whose stride heading is within ``reach_tol_deg`` of
  the target; ``time_to_reach_s`` is that time, ``distance_to_reach_m`` the trunk's path length
  (ground plane) from the start to then;
* **hold_error_deg**: mean |ψ − ψ_d| over the samples after reaching, to the end of the walk (or
  the fall); ``hold_error_stride_deg`` the same over stride headings; ``max_stride_error_after_deg``
  the largest stride-heading error after reaching (a drift back shows here).

A run that falls keeps what it measured before the fall (``fell``, ``fall_time_s``).
"""
import concurrent.futures as cf
import csv
import json
import multiprocessing as mp
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..model.scenario import ScenarioError, dump_scenario, field, load_scenario
from ..sensors.layout import N_BODY_RAW
from ..sensors.vestibular import Vestibular
from ..supraspinal.heading import HEADING_SLOT, LEFT_TURN_LATERAL
from .gait_analysis import heel_strike_indices, kinematics_body
from .reporting import jsonable
from .push import cli_scenario
from .walking import WalkScenario, simulate_walk

PAPER = {"targets_deg": [0.0, 15.0, 30.0, 45.0], "duration_s": 100.0, "distance_to_reach_m": 20.0,
         "note": "paper Fig. 8: every target approximately reached after about 20 m of walking; the 15 and 30 deg walks "
                 "reached their heading after about 12 m and turned away again at about 16 m; the offset's value is "
                 "not given (MODEL_SPEC §7.1)"}

#: the study's direction control, chosen by the sweeps in results/turn/ (README): the proportional law (the band
#: law of the paper fell within 13-27 s toward every target), gain [rad/rad], damping [s] and its rate filter [s];
#: offset [rad] = the proportional law's saturation and the band law's offset; band half-width [deg] (band law)
DEFAULT_LAW = "proportional"
DEFAULT_GAIN = 0.03
DEFAULT_RATE_GAIN_S = 0.0
DEFAULT_RATE_TAU_S = 0.5
DEFAULT_OFFSET_RAD = 0.02
DEFAULT_BAND_DEG = 3.0


def _default_walk() -> WalkScenario:
    return load_scenario(WalkScenario, None, [("heading_law", DEFAULT_LAW), ("heading_gain", DEFAULT_GAIN),
                                              ("heading_rate_gain", DEFAULT_RATE_GAIN_S),
                                              ("heading_rate_tau_s", DEFAULT_RATE_TAU_S),
                                              ("heading_offset_rad", DEFAULT_OFFSET_RAD),
                                              ("heading_band_deg", DEFAULT_BAND_DEG)])


@dataclass
class TurnScenario:
    """Scenario of ``walker turn`` (every field bounded; see the module docstring)."""

    walk: WalkScenario = field(_default_walk(),
                               doc="the walking model with its direction control (heading_law, heading_gain, "
                                   "heading_rate_gain, heading_rate_tau_s, heading_offset_rad, heading_band_deg; "
                                   "heading_target_deg and duration_s are set per run)")
    targets_deg: list[float] = field([0.0, 15.0, 30.0, 45.0], range=(-90.0, 90.0),
                                     doc="desired trunk headings, positive = left of the start heading (paper 0, 15, 30, 45)")
    duration_s: float = field(100.0, range=(1.0, 3600.0), doc="simulated time of each walk (paper 100 s)")
    reach_tol_deg: float = field(3.0, range=(0.1, 45.0), doc="a heading is reached when a stride heading is this close")
    sample_s: float = field(0.01, range=(0.001, 1.0), doc="sampling of the heading and path traces")

    def check(self):
        if not self.targets_deg:
            raise ScenarioError("targets_deg: give at least one desired heading")
        if self.walk.heading_offset_rad <= 0.0:
            raise ScenarioError("walk.heading_offset_rad = 0 switches the direction control off: allowed (0, 0.5]")
        if self.walk.heading_law == "proportional" and self.walk.heading_gain <= 0.0:
            raise ScenarioError("walk.heading_gain = 0 with walk.heading_law = proportional never turns: allowed (0, 5]")


# ------------------------------------------------------------------------ measures
def trunk_yaw(plant_state) -> np.ndarray:
    """Trunk heading ψ [rad] (positive = left) of logged plant states (rows): the unfiltered sensed
    ``euler_y`` of :class:`walker.sensors.vestibular.Vestibular` (MODEL_SPEC §2.10), the yaw of the
    trunk's lateral axis."""
    vest = Vestibular(kinematics_body())
    return np.array([vest.sensors(x)[N_BODY_RAW + HEADING_SLOT] for x in np.asarray(plant_state, float)])


def heading_measures(t, psi, path_xy, t_strides, target_deg: float, tol_deg: float) -> dict:
    """Reach and hold (module docstring) of one walk.

    ``t`` (n,), ``psi`` (n,) [rad], ``path_xy`` (n, 2) trunk COM on the ground plane [m];
    ``t_strides``: left heel strike times [s]. Returns the summary entry's fields and the stride
    headings ``stride_t_s`` (end of each stride), ``stride_heading_deg``.
    """
    t, psi = np.asarray(t, float), np.asarray(psi, float)
    path_xy = np.asarray(path_xy, float)
    target = np.radians(target_deg)
    err = np.degrees(np.arctan2(np.sin(psi - target), np.cos(psi - target)))
    ts = np.asarray(t_strides, float)
    ts = ts[(ts >= t[0]) & (ts <= t[-1])]
    st_t, st_h = [], []
    for a, b in zip(ts[:-1], ts[1:]):
        m = (t >= a) & (t < b)
        if m.any():
            st_t.append(b)
            st_h.append(float(np.degrees(np.mean(psi[m]))))
    st_t, st_h = np.array(st_t), np.array(st_h)
    st_err = st_h - target_deg
    seg = np.hypot(*np.diff(path_xy, axis=0).T) if len(t) > 1 else np.zeros(0)
    path_len = np.concatenate([[0.0], np.cumsum(seg)])
    out = {"target_deg": float(target_deg), "reached": False, "time_to_reach_s": None, "distance_to_reach_m": None,
           "hold_error_deg": None, "hold_error_stride_deg": None, "max_stride_error_after_deg": None,
           "final_stride_heading_deg": float(st_h[-1]) if len(st_h) else None,
           "stride_t_s": st_t.tolist(), "stride_heading_deg": st_h.tolist()}
    hit = np.flatnonzero(np.abs(st_err) <= tol_deg)
    if len(hit):
        k = hit[0]
        t_r = float(st_t[k])
        after = t >= t_r
        out.update(reached=True, time_to_reach_s=t_r, distance_to_reach_m=float(np.interp(t_r, t, path_len)),
                   hold_error_deg=float(np.mean(np.abs(err[after]))) if after.any() else None,
                   hold_error_stride_deg=float(np.mean(np.abs(st_err[k:]))),
                   max_stride_error_after_deg=float(np.max(np.abs(st_err[k:]))))
    return out


# ------------------------------------------------------------------------ one walk
def walk_scenario(scn: TurnScenario, target_deg: float) -> WalkScenario:
    """The walking scenario of one run: ``scn.walk`` toward ``target_deg`` for ``scn.duration_s``."""
    return load_scenario(WalkScenario, dump_scenario(scn.walk), [("duration_s", scn.duration_s),
                                                                   ("heading_target_deg", float(target_deg))])


def run_one(scn: TurnScenario, target_deg: float) -> dict:
    w = walk_scenario(scn, target_deg)
    res = simulate_walk(w)
    step = max(int(round(scn.sample_s / res.log_period_s)), 1)
    idx = np.arange(0, len(res.t), step)
    t = res.t[idx]
    p = res.trunk_position[idx]
    xy = np.column_stack([p[:, 0], -p[:, 2]])  # forward, left [m]
    psi = trunk_yaw(res.plant_state[idx])
    iL = heel_strike_indices(res.contact[:, 0], res.log_period_s)
    m = heading_measures(t, psi, xy, res.t[iL], target_deg, scn.reach_tol_deg)
    # offset on: how much of the walk the controller pushed (the target's hip-roll change, the swing leg's)
    return {**m, "fell": res.fell, "fall_time_s": res.fall_time_s, "fall_reason": res.fall_reason,
            "duration_s": res.duration_s, "distance_m": res.distance_m,
            "path_length_m": float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0,
            "wall_s": res.wall_s, "trace": {"t_s": t.tolist(), "x_m": xy[:, 0].tolist(), "y_m": xy[:, 1].tolist(),
                                             "heading_deg": np.degrees(psi).tolist()}}


def _job(scn_yaml: str, target_deg: float) -> dict:
    return run_one(load_scenario(TurnScenario, scn_yaml), target_deg)


def run_all(scn: TurnScenario, workers: int = 1, log=sys.stderr, on_result=None) -> list:
    """Every target of ``scn`` (spawned processes with ``workers`` > 1), in the order of ``targets_deg``;
    ``on_result(runs)`` after each finished walk (``runs``: the list so far, ``None`` = not yet run)."""
    targets = list(scn.targets_deg)
    out = [None] * len(targets)
    done = [0]

    def note(r):
        done[0] += 1
        if on_result is not None:
            on_result(out)
        state = f"fell at {r['fall_time_s']:.2f} s" if r["fell"] else f"walked {r['duration_s']:.0f} s"
        reach = (f"reached after {r['time_to_reach_s']:.1f} s / {r['distance_to_reach_m']:.1f} m, hold error "
                 f"{r['hold_error_deg']:.1f} deg" if r["reached"] else "not reached")
        log.write(f"[{done[0]}/{len(targets)}] target {r['target_deg']:g} deg: {state}, {reach}, final stride heading "
                  f"{r['final_stride_heading_deg']} deg ({r['wall_s']:.0f} s wall)\n")
        log.flush()

    if workers <= 1:
        for k, tg in enumerate(targets):
            out[k] = run_one(scn, tg)
            note(out[k])
        return out
    text = dump_scenario(scn)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        # the largest turns first (with fewer workers than targets they take longest to tell)
        order = sorted(range(len(targets)), key=lambda k: -abs(targets[k]))
        futs = {ex.submit(_job, text, targets[k]): k for k in order}
        for f in cf.as_completed(futs):
            out[futs[f]] = f.result()
            note(out[futs[f]])
    return out


# ------------------------------------------------------------------------ the study
_ENTRY = ("target_deg", "reached", "time_to_reach_s", "distance_to_reach_m", "hold_error_deg", "hold_error_stride_deg",
          "max_stride_error_after_deg", "final_stride_heading_deg", "fell", "fall_time_s", "fall_reason", "duration_s",
          "distance_m", "path_length_m")


def controller_summary(w: WalkScenario) -> dict:
    """The direction control of the walking scenario ``w``: its law and the law's parameters."""
    out = {"heading_law": w.heading_law, "heading_offset_rad": w.heading_offset_rad, "left_turn_lateral_sign": LEFT_TURN_LATERAL}
    if w.heading_law == "proportional":
        out.update(heading_gain=w.heading_gain, heading_rate_gain_s=w.heading_rate_gain, heading_rate_tau_s=w.heading_rate_tau_s,
                   law="delta = clip(gain * (psi_d - psi) - rate_gain * dpsi/dt, -offset, offset), dpsi/dt the heading's "
                       "filtered derivative s/(tau s + 1) (tau = 0: the sensed trunk yaw rate); added to the swing leg's "
                       "lateral hip-roll target (walker/supraspinal/heading.py)")
    else:
        out.update(heading_band_deg=w.heading_band_deg,
                   law="delta = offset * sgn(psi_d - psi) while |psi_d - psi| > band, else 0; added to the swing "
                       "leg's lateral hip-roll target (walker/supraspinal/heading.py)")
    return out


def law_title(c: dict) -> str:
    """A one-line description of :func:`controller_summary` ``c`` (figure titles, logs)."""
    if c["heading_law"] == "proportional":
        return (f"proportional: gain {c['heading_gain']:g} rad/rad, damping {c['heading_rate_gain_s']:g} s "
                f"(rate tau {c['heading_rate_tau_s']:g} s), saturation {c['heading_offset_rad']:g} rad")
    return f"offset {c['heading_offset_rad']:g} rad outside a ±{c['heading_band_deg']:g}° band"


def summarize(scn: TurnScenario, runs: list) -> dict:
    return {
        "headings": [{k: r[k] for k in _ENTRY} for r in runs],
        "paper": PAPER,
        "controller": controller_summary(scn.walk),
        "definitions": {
            "heading": "trunk yaw about the vertical, positive = left (sensed euler_y, MODEL_SPEC 2.10, unfiltered)",
            "reached": f"the first stride (left heel strike to left heel strike) whose mean heading is within "
                       f"reach_tol_deg = {scn.reach_tol_deg:g} deg of the target; time and trunk path length to its end",
            "hold_error_deg": f"mean |heading - target| of the {scn.sample_s:g}-s samples after reaching, to the end of the walk",
            "hold_error_stride_deg": "the same over stride-mean headings",
            "max_stride_error_after_deg": "largest |stride heading - target| after reaching",
        },
        "settings": {"duration_s": scn.duration_s, "reach_tol_deg": scn.reach_tol_deg, "contact_solver": scn.walk.contact_solver,
                     "controller": scn.walk.controller, "period_s": scn.walk.period_s},
    }


def write_headings_csv(path: Path, runs: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_ENTRY, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def write_paths_csv(path: Path, runs: list, every_s: float = 0.25) -> None:
    """Trunk path and heading of every walk every ``every_s`` seconds (the figure's data)."""
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["target_deg", "t_s", "x_forward_m", "y_left_m", "heading_deg"])
        for r in runs:
            tr = r["trace"]
            t = np.asarray(tr["t_s"])
            if len(t) < 2:
                continue
            step = max(int(round(every_s / (t[1] - t[0]))), 1)
            for i in range(0, len(t), step):
                w.writerow([f"{r['target_deg']:g}", f"{t[i]:.3f}", f"{tr['x_m'][i]:.4f}", f"{tr['y_m'][i]:.4f}",
                            f"{tr['heading_deg'][i]:.3f}"])


def plot_turn(path, runs: list, summary: dict):
    """Paper Fig. 8 style: (A) trunk paths on the ground (forward, left) with the target directions,
    (B) trunk heading over time (thin: sampled, thick: stride means) with the targets."""
    from .plots import _save, plt  # lazy: matplotlib (heavy) only where a figure is drawn, not in the workers

    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2))
    colors = plt.get_cmap("tab10")
    for k, r in enumerate(runs):
        c = colors(k % 10)
        tr = r["trace"]
        lab = f"{r['target_deg']:g}°" + (" (fell)" if r["fell"] else "")
        ax[0].plot(tr["x_m"], tr["y_m"], color=c, lw=1.2, label=lab)
        L = max(max(np.abs(tr["x_m"]), default=1.0), 1.0)
        a = np.radians(r["target_deg"])
        ax[0].plot([0, L * np.cos(a)], [0, L * np.sin(a)], color=c, lw=0.7, ls=":")
        if r["reached"]:
            i = int(np.searchsorted(tr["t_s"], r["time_to_reach_s"]))
            i = min(i, len(tr["t_s"]) - 1)
            ax[0].plot(tr["x_m"][i], tr["y_m"][i], "o", color=c, ms=4)
            ax[1].axvline(r["time_to_reach_s"], color=c, lw=0.6, ls=":")
        ax[1].plot(tr["t_s"], tr["heading_deg"], color=c, lw=0.3, alpha=0.6)
        ax[1].plot(r["stride_t_s"], r["stride_heading_deg"], color=c, lw=1.5, label=lab)
        ax[1].axhline(r["target_deg"], color=c, lw=0.7, ls="--")
    ax[0].set_xlabel("forward [m]")
    ax[0].set_ylabel("left [m]")
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set_title("A: trunk path (dots: reached; dotted: target direction)", fontsize=9)
    ax[0].legend(fontsize=7)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("trunk heading [deg] (positive = left)")
    ax[1].set_title("B: heading (thin: samples, thick: stride means)", fontsize=9)
    c = summary["controller"]
    return _save(fig, path, dpi=80, title=f"direction control, {law_title(c)} (paper Fig. 8: ≈20 m to the target)")


def run_turn(scn: TurnScenario, out_dir, *, workers: int = 1, log=sys.stderr) -> dict:
    """Run the study and write ``summary.json``, ``headings.csv``, ``paths.csv``, ``turn.png``, ``scenario.yaml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    wall0 = _time.perf_counter()

    def write(runs, complete: bool):
        done = [r for r in runs if r is not None]
        summary = summarize(scn, done)
        summary["complete"] = complete
        summary["pending_targets_deg"] = [t for t, r in zip(scn.targets_deg, runs) if r is None]
        summary["wall_s"] = _time.perf_counter() - wall0
        summary["workers"] = workers
        write_headings_csv(out / "headings.csv", done)
        write_paths_csv(out / "paths.csv", done)
        (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
        plot_turn(out / "turn.png", done, summary)
        return summary

    # every finished walk is written at once: a study stopped early keeps what it has ("complete": false)
    runs = run_all(scn, workers=workers, log=log, on_result=lambda r: write(r, False))
    return write(runs, True)


# ------------------------------------------------------------------------ command line
def run_cli(args) -> int:
    extra = []
    if getattr(args, "target", None):
        extra.append(("targets_deg", [float(v) for v in args.target]))
    if getattr(args, "duration", None) is not None:
        extra.append(("duration_s", float(args.duration)))
    scn = cli_scenario(args, "turn", TurnScenario, extra)
    if scn is None:
        return 2
    out = Path(args.out or "runs/turn")
    s = run_turn(scn, out, workers=args.workers)
    print(json.dumps(jsonable({"headings": s["headings"], "controller": s["controller"], "paper": s["paper"]}), indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0
