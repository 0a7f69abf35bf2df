r"""Speed control by the trunk lean (paper "Direction and speed control", Fig. 7; MODEL_SPEC §7.1).

``walker speed`` walks the model with ``n_leans`` trunk-lean references θ_ref drawn uniformly from
[``lean_min_deg``, ``lean_max_deg``] (seeded; or the explicit list ``leans_deg``), ``duration_s``
each, and reports the steady-state speed and cadence against the lean, the linear fit of speed
on lean with its R², and the original model's own table (MODEL_SPEC §7.1, the authors' historic
runs, ``reference_data.velocity_control`` of ``walker/model/data/flexiblewalker_params.json``).

θ_ref is the trunk-lean target of the stance module M3 (MODEL_SPEC §5), ``θ_ref = −p41``: a run at
lean λ [deg] sets ``walk.params.theta0 = −radians(λ)``; every other parameter is the walking
model's (``walk``, the default set ``drake`` unless ``--params`` says otherwise). Paper: 13 leans
in 6–8.5°, 40 s each, speeds 0.98–1.58 m/s, R² = 0.9157; higher speed with LOWER cadence.

Definitions (:func:`steady_gait`)
---------------------------------
Steady state = the heel strikes (both feet, :func:`walker.studies.gait_analysis.heel_strike_indices`)
after ``settle_s``; with ``t_k`` their times and ``p_k`` the trunk COM on the ground plane there:

.. math::

    v = \frac{\sum_k \lVert p^{L}_{k} - p^{L}_{k-1}\rVert}{t^{L}_{last} - t^{L}_{first}},\qquad
    f = 60\,\frac{n - 1}{t_{last} - t_{first}}\ \text{steps/min}

the speed over whole strides of the left foot (the trunk's path between its heel strikes, so the
lateral sway of single steps cancels and a curved path counts its length) and the cadence over all
``n`` steady heel strikes. A run that falls keeps the values of its steps before the fall (if at
least two left heel strikes after ``settle_s`` exist; else ``None``) and is listed in ``fell``.

Fit (:func:`linear_fit`): ordinary least squares of speed [m/s] on lean [deg] over the runs that did
not fall, ``R² = 1 − SS_res / SS_tot``.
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

from ..model.params import raw
from ..model.scenario import ScenarioError, dump_scenario, field, load_scenario
from .gait_analysis import heel_strike_indices
from .reporting import jsonable
from .push import cli_scenario
from .walking import WalkScenario, simulate_walk

PAPER = {"speed_range_m_s": [0.98, 1.58], "r2": 0.9157, "n_leans": 13, "lean_range_deg": [6.0, 8.5], "duration_s": 40.0,
         "note": "paper Fig. 7: speed roughly linear in the trunk lean (R^2 = 0.9157), cadence falls as speed rises"}


def original_model() -> dict:
    """The authors' historic speed runs (MODEL_SPEC §7.1): ``lean_deg``, ``speed_m_s``,
    ``cadence_steps_per_min`` and their own linear fit (:func:`linear_fit`)."""
    vc = raw()["reference_data"]["velocity_control"]
    lean = np.degrees(np.asarray(vc["theta_tar_rad"], float))
    speed = np.asarray(vc["speed_m_s"], float)
    return {"lean_deg": lean.tolist(), "speed_m_s": speed.tolist(),
            "cadence_steps_per_min": (60.0 * np.asarray(vc["cadence_steps_s"], float)).tolist(),
            "fit": linear_fit(lean, speed), "source": vc.get("source")}


@dataclass
class SpeedScenario:
    """Scenario of ``walker speed`` (every field bounded; see the module docstring)."""

    walk: WalkScenario = field(WalkScenario(), doc="the walking model (its duration_s and params.theta0 are set per run)")
    n_leans: int = field(13, range=(1, 100), doc="number of trunk-lean references drawn (paper 13)")
    lean_min_deg: float = field(6.0, range=(0.0, 20.0), doc="lower end of the uniform draw (paper 6 deg)")
    lean_max_deg: float = field(8.5, range=(0.0, 20.0), doc="upper end of the uniform draw (paper 8.5 deg)")
    seed: int = field(12, range=(0, 2**31 - 1), doc="seed of the uniform draw (numpy default_rng)")
    leans_deg: list[float] = field([], range=(0.0, 20.0), doc="if given: exactly these leans [deg], no draw")
    duration_s: float = field(40.0, range=(1.0, 3600.0), doc="simulated time of each run (paper 40 s)")
    settle_s: float = field(10.0, range=(0.0, 3600.0),
                            doc="start-up left out of the steady-state speed and cadence (heel strikes after this)")

    def check(self):
        if self.lean_min_deg > self.lean_max_deg:
            raise ScenarioError(f"lean_min_deg = {self.lean_min_deg} must not exceed lean_max_deg = {self.lean_max_deg}")
        if self.settle_s >= self.duration_s:
            raise ScenarioError(f"settle_s = {self.settle_s} must be below duration_s = {self.duration_s}")

    def leans(self) -> list[float]:
        """The trunk-lean references [deg] of the study, in run order."""
        if self.leans_deg:
            return [float(v) for v in self.leans_deg]
        rng = np.random.default_rng(self.seed)
        return rng.uniform(self.lean_min_deg, self.lean_max_deg, self.n_leans).tolist()


# ------------------------------------------------------------------------ measures
def steady_gait(t_left, p_left, t_all, settle_s: float) -> dict:
    """Steady-state speed and cadence (module docstring) from heel strikes.

    ``t_left`` (k,) / ``p_left`` (k, 2): left heel strike times [s] and the trunk COM on the ground
    plane there [m]; ``t_all``: every heel strike time (both feet) [s]. Returns ``{speed_m_s,
    cadence_steps_per_min, n_steps, t_first_s, t_last_s}`` (``None`` values if fewer than two left
    strikes, or three strikes in all, follow ``settle_s``).
    """
    t_left, p_left = np.asarray(t_left, float), np.asarray(p_left, float).reshape(-1, 2)
    t_all = np.sort(np.asarray(t_all, float))
    keep = t_left >= settle_s
    tl, pl = t_left[keep], p_left[keep]
    ta = t_all[t_all >= settle_s]
    out = {"speed_m_s": None, "cadence_steps_per_min": None, "n_steps": int(len(ta)), "t_first_s": None, "t_last_s": None}
    if len(tl) >= 2 and tl[-1] > tl[0]:
        out["speed_m_s"] = float(np.sum(np.hypot(*np.diff(pl, axis=0).T)) / (tl[-1] - tl[0]))
    if len(ta) >= 3 and ta[-1] > ta[0]:
        out["cadence_steps_per_min"] = float(60.0 * (len(ta) - 1) / (ta[-1] - ta[0]))
        out["t_first_s"], out["t_last_s"] = float(ta[0]), float(ta[-1])
    return out


def linear_fit(x, y) -> dict:
    """Least-squares line ``y = slope · x + intercept`` and ``r2 = 1 − SS_res/SS_tot``
    (``None`` values with fewer than two distinct x)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    if len(x) < 2 or np.ptp(x) == 0:
        return {"slope": None, "intercept": None, "r2": None, "n": int(len(x))}
    xm, ym = x.mean(), y.mean()
    slope = float(np.sum((x - xm) * (y - ym)) / np.sum((x - xm) ** 2))
    intercept = float(ym - slope * xm)
    ss_res = float(np.sum((y - (slope * x + intercept)) ** 2))
    ss_tot = float(np.sum((y - ym) ** 2))
    return {"slope": slope, "intercept": intercept, "r2": (1.0 - ss_res / ss_tot) if ss_tot > 0 else None, "n": int(len(x))}


# ------------------------------------------------------------------------ one run
def walk_scenario(scn: SpeedScenario, lean_deg: float) -> WalkScenario:
    """The walking scenario of one run: ``scn.walk`` with θ_ref = ``lean_deg`` and ``scn.duration_s``."""
    return load_scenario(WalkScenario, dump_scenario(scn.walk), [("duration_s", scn.duration_s),
                                                                   ("params.theta0", -float(np.radians(lean_deg)))])


def run_one(scn: SpeedScenario, lean_deg: float) -> dict:
    """Walk at trunk lean ``lean_deg`` and measure (module docstring); also a per-stride trace."""
    w = walk_scenario(scn, lean_deg)
    res = simulate_walk(w)
    t = res.t
    p = res.trunk_position[:, [0, 2]]
    iL = heel_strike_indices(res.contact[:, 0], res.log_period_s)
    iR = heel_strike_indices(res.contact[:, 1], res.log_period_s)
    t_all = np.concatenate([t[iL], t[iR]])
    settle = scn.settle_s if not res.fell else min(scn.settle_s, 0.5 * res.duration_s)
    g = steady_gait(t[iL], p[iL], t_all, settle)
    stride_v = (np.hypot(*np.diff(p[iL], axis=0).T) / np.diff(t[iL])) if len(iL) >= 2 else np.zeros(0)
    return {"lean_deg": float(lean_deg), "theta0": w.params.theta0, **g, "settle_s": settle, "fell": res.fell,
            "fall_time_s": res.fall_time_s, "fall_reason": res.fall_reason, "duration_s": res.duration_s,
            "distance_m": res.distance_m, "wall_s": res.wall_s,
            "stride_t_s": t[iL][1:].tolist(), "stride_speed_m_s": stride_v.tolist()}


def _job(scn_yaml: str, lean_deg: float) -> dict:
    return run_one(load_scenario(SpeedScenario, scn_yaml), lean_deg)


def run_all(scn: SpeedScenario, workers: int = 1, log=sys.stderr) -> list:
    """Every lean of ``scn`` (in spawned processes with ``workers`` > 1), in the order of :meth:`SpeedScenario.leans`."""
    leans = scn.leans()
    out = [None] * len(leans)
    done = 0

    def note(k, r):
        state = (f"fell at {r['fall_time_s']:.2f} s" if r["fell"] else "walked")
        v = "-" if r["speed_m_s"] is None else f"{r['speed_m_s']:.3f} m/s"
        c = "-" if r["cadence_steps_per_min"] is None else f"{r['cadence_steps_per_min']:.1f} steps/min"
        log.write(f"[{done}/{len(leans)}] lean {r['lean_deg']:.3f} deg: {state}, steady speed {v}, cadence {c} "
                  f"({r['wall_s']:.0f} s wall)\n")
        log.flush()

    if workers <= 1:
        for k, lean in enumerate(leans):
            out[k] = run_one(scn, lean)
            done += 1
            note(k, out[k])
        return out
    text = dump_scenario(scn)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futs = {ex.submit(_job, text, lean): k for k, lean in enumerate(leans)}
        for f in cf.as_completed(futs):
            k = futs[f]
            out[k] = f.result()
            done += 1
            note(k, out[k])
    return out


# ------------------------------------------------------------------------ the study
def summarize(scn: SpeedScenario, runs: list) -> dict:
    lean = [r["lean_deg"] for r in runs]
    speed = [r["speed_m_s"] for r in runs]
    cad = [r["cadence_steps_per_min"] for r in runs]
    ok = [k for k, r in enumerate(runs) if not r["fell"] and r["speed_m_s"] is not None]
    fit = linear_fit([lean[k] for k in ok], [speed[k] for k in ok])
    cfit = linear_fit([lean[k] for k in ok], [cad[k] for k in ok if cad[k] is not None]) if all(
        cad[k] is not None for k in ok) else None
    v_ok = [speed[k] for k in ok]
    return {
        "lean_deg": lean, "speed_m_s": speed, "cadence_steps_per_min": cad,
        "fit": {k: fit[k] for k in ("slope", "intercept", "r2")},
        "speed_range_m_s": [min(v_ok), max(v_ok)] if v_ok else None,
        "fell": [bool(r["fell"]) for r in runs],
        "paper": PAPER,
        "n_walked": len(ok), "n_fell": sum(bool(r["fell"]) for r in runs),
        "fit_n": fit["n"], "fit_units": "speed [m/s] = slope [m/s/deg] * lean [deg] + intercept [m/s]",
        "cadence_fit": None if cfit is None else {k: cfit[k] for k in ("slope", "intercept", "r2")},
        "fall_time_s": [r["fall_time_s"] for r in runs], "fall_reason": [r["fall_reason"] for r in runs],
        "original_model": original_model(),
        "definitions": {
            "speed_m_s": f"trunk COM path length over the left strides whose heel strikes follow settle_s = {scn.settle_s:g} s, "
                         "divided by their duration (fallen runs: the strides before the fall)",
            "cadence_steps_per_min": "60 (n - 1) / (t_last - t_first) over the n heel strikes (both feet) after settle_s",
            "fit": "least squares of speed on lean over the runs that did not fall; r2 = 1 - SS_res / SS_tot",
            "lean_deg": "trunk-lean reference theta_ref = -theta0 (p41) of stance module M3",
        },
        "settings": {"duration_s": scn.duration_s, "settle_s": scn.settle_s, "seed": scn.seed,
                     "lean_range_deg": [scn.lean_min_deg, scn.lean_max_deg], "explicit_leans": bool(scn.leans_deg),
                     "contact_solver": scn.walk.contact_solver, "controller": scn.walk.controller, "period_s": scn.walk.period_s},
    }


_CSV = ("lean_deg", "theta0", "speed_m_s", "cadence_steps_per_min", "n_steps", "t_first_s", "t_last_s", "fell", "fall_time_s",
        "fall_reason", "distance_m", "duration_s", "wall_s")


def write_runs_csv(path: Path, runs: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV, extrasaction="ignore")
        w.writeheader()
        for r in runs:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def plot_speed(path, summary: dict, runs: list | None = None):
    """Paper Fig. 7 style: speed and cadence against the trunk lean (ours: dots, fallen runs crosses;
    the fit line; the original model's table), and the per-stride speed of every run over time."""
    from .plots import _save, plt  # lazy: matplotlib (heavy) only where a figure is drawn, not in the workers

    n_ax = 3 if runs else 2
    fig, ax = plt.subplots(1, n_ax, figsize=(4.2 * n_ax, 3.6))
    lean = np.array(summary["lean_deg"], float)
    sp = np.array([np.nan if v is None else v for v in summary["speed_m_s"]], float)
    cad = np.array([np.nan if v is None else v for v in summary["cadence_steps_per_min"]], float)
    fell = np.array(summary["fell"], bool)
    om = summary["original_model"]
    ax[0].plot(om["lean_deg"], om["speed_m_s"], "s", color="0.6", mfc="none", label=f"original model (R² {om['fit']['r2']:.2f})")
    ax[0].plot(lean[~fell], sp[~fell], "o", color="tab:blue", label="this model")
    if fell.any():
        ax[0].plot(lean[fell], sp[fell], "x", color="tab:red", label="fell (partial)")
    f = summary["fit"]
    if f["slope"] is not None:
        xx = np.linspace(min(lean.min(), min(om["lean_deg"])), max(lean.max(), max(om["lean_deg"])), 2)
        ax[0].plot(xx, f["slope"] * xx + f["intercept"], "-", color="tab:red", lw=1,
                   label=f"fit R² {f['r2']:.2f}" if f["r2"] is not None else "fit")
    ax[0].set_xlabel("trunk lean reference θ_ref [deg]")
    ax[0].set_ylabel("steady speed [m/s]")
    ax[0].legend(fontsize=7)
    ax[1].plot(om["lean_deg"], om["cadence_steps_per_min"], "s", color="0.6", mfc="none", label="original model")
    ax[1].plot(lean[~fell], cad[~fell], "o", color="tab:blue", label="this model")
    if fell.any():
        ax[1].plot(lean[fell], cad[fell], "x", color="tab:red", label="fell (partial)")
    ax[1].set_xlabel("trunk lean reference θ_ref [deg]")
    ax[1].set_ylabel("cadence [steps/min]")
    ax[1].legend(fontsize=7)
    if runs:
        cmap = plt.get_cmap("viridis")
        lo, hi = lean.min(), max(lean.max(), lean.min() + 1e-9)
        for r in runs:
            ax[2].plot(r["stride_t_s"], r["stride_speed_m_s"], lw=0.8, color=cmap((r["lean_deg"] - lo) / (hi - lo)),
                       ls="--" if r["fell"] else "-")
        ax[2].axvline(summary["settings"]["settle_s"], color="0.5", lw=0.8, ls=":")
        ax[2].set_xlabel("time [s]")
        ax[2].set_ylabel("stride speed [m/s]")
        ax[2].set_title("per stride (colour: lean; dashed: fell)", fontsize=8)
    rng = summary["speed_range_m_s"]
    title = (f"speed vs trunk lean: {summary['n_walked']} of {len(lean)} walked, "
             + (f"{rng[0]:.2f}-{rng[1]:.2f} m/s" if rng else "none walked")
             + (f", R² {f['r2']:.2f}" if f["r2"] is not None else "") + " (paper 0.98-1.58 m/s, R² 0.92)")
    return _save(fig, path, dpi=80, title=title)


def run_speed(scn: SpeedScenario, out_dir, *, workers: int = 1, log=sys.stderr) -> dict:
    """Run the study and write ``summary.json``, ``runs.csv``, ``speed.png`` and ``scenario.yaml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    wall0 = _time.perf_counter()
    runs = run_all(scn, workers=workers, log=log)
    summary = summarize(scn, runs)
    summary["wall_s"] = _time.perf_counter() - wall0
    summary["workers"] = workers
    write_runs_csv(out / "runs.csv", runs)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    plot_speed(out / "speed.png", summary, runs)
    return summary


# ------------------------------------------------------------------------ command line
def run_cli(args) -> int:
    extra = []
    if getattr(args, "lean", None):
        extra.append(("leans_deg", [float(v) for v in args.lean]))
    if getattr(args, "duration", None) is not None:
        extra.append(("duration_s", float(args.duration)))
    scn = cli_scenario(args, "speed", SpeedScenario, extra)
    if scn is None:
        return 2
    out = Path(args.out or "runs/speed")
    s = run_speed(scn, out, workers=args.workers)
    keys = ("lean_deg", "speed_m_s", "cadence_steps_per_min", "fit", "speed_range_m_s", "fell", "paper")
    print(json.dumps(jsonable({k: s[k] for k in keys}), indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0
