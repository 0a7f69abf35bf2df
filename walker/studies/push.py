"""Push recovery (paper "Robustness"): how hard a push at the trunk the walking model survives.

Protocol (paper; MODEL_SPEC §7.1 "Pushes")
------------------------------------------
A force pulse of ``pulse_s`` = 0.2 s at the trunk's centre of mass starts at a heel strike of
steady walking, directed forward, backward, medially or laterally. Its magnitude starts at
``start_force_N`` = 50 N and rises in ``coarse_step_N`` = 50 N steps until the first fall; then,
from the last force survived, in ``fine_step_N`` = 5 N steps until the next fall (a 5-N stage that
reaches the coarse failure force stops there: that force is known to fall). The threshold is the
largest force survived. If 50 N already falls, the fine stage starts from 0 N. Paper: 340 N
lateral, 305 N medial, 165 N forward, 130 N backward (one onset; the paper does not say which).

Onsets: the protocol is repeated at ``onsets`` heel strikes, the first after ``walk_in_s`` of
walking from the spec's initial state, the next ones every ``onset_spacing_steps`` heel strikes
(odd: the legs alternate). The summary reports the minimum and the median over onsets.

Definitions
-----------
* **Directions** (:func:`walker.body.perturbation.push_direction`): forward/backward along the walking
  heading at onset (the trunk's horizontal displacement over the last stride before it);
  **lateral** = toward the side of the stance leg at onset (the leg whose heel strike starts the
  pulse; at a left heel strike, to the walker's left), **medial** = toward the other side.
* **Survived**: no stop condition of MODEL_SPEC §2.8 (trunk COM below 1 m, a foot above 0.7 m,
  a knee outside [5°, 195°]), checked after every plant step, and no simulation error from the
  onset until ``survive_s`` after the pulse ends.
* **Steps to recover**: per step (heel strike k) the step length and width (ankle of the striking
  leg relative to the other, along / across the heading) and the speed (trunk COM over the stride
  ending at k); the band is the mean of the ``reference_steps`` steps before the onset ±
  max(``recovery_sd`` · SD, floor) (floors ``recovery_length_m``, ``recovery_width_m``,
  ``recovery_speed_m_s``). Steps are counted from the onset's heel strike (step 1 = the next
  heel strike). ``steps_to_recover`` = j − 1 for the first step j from which every step to the
  end of the trial is inside the band for all three measures, provided at least
  ``recovery_hold_steps`` such steps were seen; else ``None`` (not back within the trial).

Efficiency: every process walks up once, keeps a copy of the context at every onset and runs
each trial from that copy (``SetTimeStateAndParametersFrom`` + ``Initialize``), the pulse being a
numeric parameter of :class:`walker.body.perturbation.PushPulse`. A restored trial is bit-identical to
one simulated from t = 0 with the same pulse (checked in ``tests/test_push.py``): every block of the
walking diagram keeps its state in the context; the Python attributes some blocks hold are
memos of their inputs or scratch contexts that are overwritten before use.
"""
import concurrent.futures as cf
import csv
import dataclasses
import json
import multiprocessing as mp
import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..body.kinematics import FOOT_ROWS, chain_kinematics
from ..body.perturbation import DIRECTIONS, push_direction, push_direction_angle
from ..body.plant import FOOT_COM, failure_reason, world_to_model
from ..model.names import PAPER_PUSH_N
from ..model.params import LEGS
from ..model.scenario import ScenarioError, dump_scenario, field, load_scenario
from ..sensors.contact import ContactSensor
from .gait_analysis import MIN_SWING_S, heel_strike_indices, markers_at
from .reporting import advance_monitored, is_divergence, jsonable
from .walking import WalkScenario, load_params_file, make_simulator, walk_simulator

#: the paper's thresholds [N] (largest force survived, 0.2-s pulses at the trunk)
PAPER_N = PAPER_PUSH_N


@dataclass
class PushScenario:
    """Scenario of ``walker push`` (every field bounded; see the module docstring)."""

    walk: WalkScenario = field(WalkScenario(), doc="the walking model (its duration_s is not used)")
    walk_in_s: float = field(8.0, range=(1.0, 600.0), doc="walking before the first onset (the first heel strike after this)")
    onsets: int = field(4, range=(1, 40), doc="heel strikes at which the protocol is repeated")
    onset_spacing_steps: int = field(3, range=(1, 21), doc="heel strikes from one onset to the next (odd: legs alternate)")
    first_leg: str = field("left", choices=LEGS, doc="leg of the first onset's heel strike")
    pulse_s: float = field(0.2, range=(0.001, 2.0), doc="pulse duration (paper 0.2 s)")
    directions: list[str] = field(list(DIRECTIONS), choices=DIRECTIONS, doc="push directions")
    start_force_N: float = field(50.0, range=(1.0, 5000.0), doc="first force of the protocol (paper 50 N)")
    coarse_step_N: float = field(50.0, range=(1.0, 1000.0), doc="step until the first fall (paper 50 N)")
    fine_step_N: float = field(5.0, range=(0.1, 1000.0), doc="step after the first fall (paper 5 N)")
    max_force_N: float = field(1000.0, range=(1.0, 10000.0), doc="the protocol stops here (threshold >= this)")
    forces_N: list[float] = field([], range=(0.0, 10000.0), doc="if given: exactly these forces, no search")
    survive_s: float = field(4.0, range=(0.2, 60.0), doc="a trial survives when the model is up this long after the pulse")
    reference_steps: int = field(8, range=(3, 50), doc="steps before the onset that define the unperturbed gait")
    recovery_sd: float = field(3.0, range=(0.5, 10.0), doc="recovery band half-width in SDs of the reference steps")
    recovery_length_m: float = field(0.03, range=(0.0, 0.5), doc="smallest half-width of the step-length band")
    recovery_width_m: float = field(0.03, range=(0.0, 0.5), doc="smallest half-width of the step-width band")
    recovery_speed_m_s: float = field(0.05, range=(0.0, 1.0), doc="smallest half-width of the speed band")
    recovery_hold_steps: int = field(2, range=(1, 20), doc="in-band steps needed at the end of a trial to count as recovered")

    def check(self):
        if not self.directions:
            raise ScenarioError("directions: give at least one of " + ", ".join(DIRECTIONS))
        if len(set(self.directions)) != len(self.directions):
            raise ScenarioError(f"directions = {self.directions}: each direction at most once")
        if self.fine_step_N > self.coarse_step_N:
            raise ScenarioError(f"fine_step_N = {self.fine_step_N} must not exceed coarse_step_N = {self.coarse_step_N}")
        if self.start_force_N > self.max_force_N:
            raise ScenarioError(f"start_force_N = {self.start_force_N} must not exceed max_force_N = {self.max_force_N}")


# ------------------------------------------------------------------------ protocol logic
def threshold_search(survives, start: float = 50.0, coarse: float = 50.0, fine: float = 5.0, maximum: float = 1000.0):
    """The paper's stepping protocol around a trial function ``survives(force) -> bool``.

    Forces ``start, start + coarse, …`` until the first fall at ``F_fail`` (or ``maximum``), then
    ``F_last + fine, F_last + 2 fine, …`` from the last force survived (0 if ``start`` fell) until
    the next fall or ``F_fail`` (known to fall, not re-run). Returns ``(threshold, first_failed,
    trials)``: the largest force survived (0 if none), the smallest force above it that fell
    (``None`` if ``maximum`` was survived) and ``[(force, stage, survived)]`` in the order run.
    """
    trials = []
    last_ok, f = 0.0, float(start)
    fail = None
    while f <= maximum + 1e-9:
        ok = bool(survives(f))
        trials.append((f, "coarse", ok))
        if not ok:
            fail = f
            break
        last_ok, f = f, f + coarse
    if fail is None:
        return last_ok, None, trials
    f = last_ok + fine
    while f < fail - 1e-9:
        ok = bool(survives(f))
        trials.append((f, "fine", ok))
        if not ok:
            return last_ok, f, trials
        last_ok, f = f, f + fine
    return last_ok, fail, trials


def over_onsets(values) -> dict:
    """``{"min", "median", "n"}`` of a direction's thresholds over onsets (``None`` entries skipped)."""
    v = np.array([x for x in values if x is not None], float)
    if len(v) == 0:
        return {"min": None, "median": None, "n": 0}
    return {"min": float(v.min()), "median": float(np.median(v)), "n": int(len(v))}


# ------------------------------------------------------------------------ gait steps
def _horizontal(p):
    """Model-axes points (..., 3) -> ground-plane (x forward, z right) (..., 2)."""
    return np.asarray(p)[..., [0, 2]]


def step_records(body, t, x, contact, log_period, t_min=-np.inf):
    """Heel strikes of a logged walk after ``t_min``: ``[(t, leg, trunk_xz, ankle_L_xz, ankle_R_xz)]`` by time."""
    ev = []
    for k, leg in enumerate(LEGS):
        for i in heel_strike_indices(contact[:, k], log_period):
            if t[i] > t_min:
                ev.append((int(i), leg))
    ev.sort()
    if not ev:
        return []
    m = markers_at(body, x, [i for i, _ in ev])  # Ball_R, ankle_R, hip_R, trunk, hip_L, Ball_L, ankle_L
    return [(float(t[i]), leg, _horizontal(m[j, 3]), _horizontal(m[j, 6]), _horizontal(m[j, 1])) for j, (i, leg) in enumerate(ev)]


def step_measures(records) -> list:
    """Per heel strike k ≥ 2 of ``records`` (:func:`step_records`): ``{t, leg, length_m, width_m,
    speed_m_s}``; heading and speed from the trunk over the stride k−2 → k."""
    out = []
    for k in range(2, len(records)):
        t, leg, pT, aL, aR = records[k]
        t0, _, pT0, _, _ = records[k - 2]
        d = pT - pT0
        n = float(np.hypot(*d))
        if n <= 0 or t <= t0:
            continue
        h = d / n
        lat = np.array([-h[1], h[0]])
        front, back = (aL, aR) if leg == "left" else (aR, aL)
        dv = front - back
        out.append({"t": t, "leg": leg, "length_m": float(dv @ h), "width_m": float(abs(dv @ lat)), "speed_m_s": n / (t - t0)})
    return out


_MEASURES = ("length_m", "width_m", "speed_m_s")


def recovery_band(reference: list, scn: PushScenario) -> dict:
    """``{measure: (mean, half_width)}`` of the unperturbed steps (module docstring)."""
    floors = {"length_m": scn.recovery_length_m, "width_m": scn.recovery_width_m, "speed_m_s": scn.recovery_speed_m_s}
    band = {}
    for m in _MEASURES:
        v = np.array([s[m] for s in reference])
        band[m] = (float(v.mean()), float(max(scn.recovery_sd * v.std(ddof=1), floors[m])))
    return band


def steps_to_recover(after: list, band: dict, hold: int):
    """``j − 1`` for the first step ``j`` (1-based) of ``after`` from which every step is inside ``band``
    (at least ``hold`` steps), else ``None``."""
    inside = [all(abs(s[m] - band[m][0]) <= band[m][1] for m in _MEASURES) for s in after]
    j = len(inside)
    while j > 0 and inside[j - 1]:
        j -= 1
    if len(inside) - j < hold:
        return None
    return j  # = (j + 1) − 1 with 1-based step numbers


# ------------------------------------------------------------------------ the walking model with onsets
@dataclass
class Onset:
    """A heel strike of steady walking at which pushes start."""

    index: int
    leg: str
    time_s: float
    heading_W: np.ndarray  # Drake world (x, y), unit
    context: object  # copy of the root context at the heel strike
    records: list  # heel strikes of the walk-up up to and including this one
    band: dict


class PushTrials:
    """One walking simulator, walked up once, and push trials from copies of its context."""

    def __init__(self, scn: PushScenario):
        self.scn = scn
        self.wd, self.sim = make_simulator(scn.walk, push=True)
        self.ctx = self.sim.get_mutable_context()
        self.pc = self.wd.plant.GetMyContextFromRoot(self.ctx)
        self.push_ctx = self.wd.push.GetMyMutableContextFromRoot(self.ctx)
        self.contact = ContactSensor(self.wd.body)  # the flags of the plant state, for either controller
        self.period = scn.walk.period_s
        self.onsets: list[Onset] = []
        self._walk_ctx = None  # where the walk-up continues
        self._strikes_seen = 0
        self._off = {leg: 0.0 for leg in LEGS}
        self._prev = np.ones(2, bool)
        self._first_strike = 0
        self.walk_up_wall_s = 0.0
        self.walk_up_error = None
        self._chain, self._q_index = self.wd.body.chain_constants(), np.asarray(self.wd.body.q_joint_index)

    # -- walk-up
    def walk(self):
        """Walk the first ``walk_in_s`` as :func:`walker.studies.walking.simulate_walk` would (stop
        conditions after every step) and return its :class:`~walker.studies.walking.WalkResult`; the
        onsets then follow from where it ended. Only before the first onset. A fall makes every
        onset raise RuntimeError."""
        if self.onsets or self.ctx.get_time() > 0.0:
            raise RuntimeError("PushTrials.walk: only once, before the first onset")
        wall0 = _time.perf_counter()
        res = walk_simulator(dataclasses.replace(self.scn.walk, duration_s=self.scn.walk_in_s), self.wd, self.sim)
        if res.fell:
            self.walk_up_error = f"the walk-up fell at t = {res.fall_time_s:.2f} s before the onsets: {res.fall_reason}"
        self.walk_up_wall_s += _time.perf_counter() - wall0
        return res

    def _flags(self):
        return self.contact.flags(self.wd.plant.GetPositionsAndVelocities(self.pc)) > 0.5

    def _records(self, t_max):
        lg = self.wd.loggers
        t = lg["plant_state"].FindLog(self.ctx).sample_times()
        x = lg["plant_state"].FindLog(self.ctx).data().T
        c = lg["contact"].FindLog(self.ctx).data().T
        keep = t <= t_max + 1e-9
        return step_records(self.wd.body, t[keep], x[keep], c[keep], self.scn.walk.log_period_s)

    def onset(self, k: int) -> Onset:
        """The ``k``-th onset (0-based), walking further if needed; raises RuntimeError if the walk-up falls."""
        if self.walk_up_error is not None:
            raise RuntimeError(self.walk_up_error)
        try:
            return self._onset(k)
        except RuntimeError as e:  # no onset after a failed walk-up (the simulator's context is spent)
            self.walk_up_error = str(e)
            raise

    def _onset(self, k: int) -> Onset:
        wall0 = _time.perf_counter()
        scn = self.scn
        while len(self.onsets) <= k:
            if self._walk_ctx is not None:  # continue the walk-up from the last onset (trials used the logs)
                self.ctx.SetTimeStateAndParametersFrom(self._walk_ctx)
                self.sim.Initialize()
                self._clear_logs()
            self.wd.push.set_pulse(self.push_ctx, np.inf, 0.0, np.zeros(3))
            if not self.onsets:
                self.sim.AdvanceTo(scn.walk_in_s)
                self._check_up()
                self._prev = self._flags().copy()
            n_next = len(self.onsets)
            while True:
                t = self.ctx.get_time() + self.period
                try:
                    self.sim.AdvanceTo(t)
                except RuntimeError as e:
                    if not is_divergence(e):
                        raise
                    raise RuntimeError(f"the walk-up diverged at t = {t:.3f} s before onset {n_next + 1}: {e}") from e
                f = self._flags()
                strike = None
                for i, leg in enumerate(LEGS):  # the debounce of walking.heel_strikes, online
                    if not f[i]:
                        self._off[leg] += self.period
                        continue
                    if not self._prev[i] and self._off[leg] >= MIN_SWING_S - 1e-9:
                        strike = leg
                    self._off[leg] = 0.0
                self._prev = f.copy()
                if strike is None:
                    continue
                self._check_up()
                self._strikes_seen += 1
                # the first onset: the first strike of first_leg; then every onset_spacing_steps strikes
                if n_next == 0 and strike != scn.first_leg:
                    continue
                if n_next > 0 and self._strikes_seen - self._first_strike < n_next * scn.onset_spacing_steps:
                    continue
                if n_next == 0:
                    self._first_strike = self._strikes_seen
                break
            t_on = float(self.ctx.get_time())
            # the log's heel strikes before this one, and this one from the current state (the log
            # holds the sample of t_on only after the next step)
            t_prev = self.onsets[-1].time_s if self.onsets else -np.inf
            recs = [r for r in self._records(t_on) if t_prev + 0.5 * MIN_SWING_S < r[0] < t_on - 0.5 * MIN_SWING_S]
            recs = (self.onsets[-1].records if self.onsets else []) + recs
            kin = self.wd.body.forward_kinematics(self.pc)
            recs.append((t_on, strike, _horizontal(kin.p_trunk), _horizontal(kin.p_ankle[0]), _horizontal(kin.p_ankle[1])))
            ref = step_measures(recs)[-scn.reference_steps:]
            if len(ref) < 3:
                raise RuntimeError(f"onset {n_next + 1} at t = {t_on:.3f} s: fewer than 3 steps before it; raise walk_in_s")
            d = recs[-1][2] - recs[-3][2]  # model (x, z right) over the last stride
            heading = np.array([d[0], -d[1]]) / np.hypot(*d)  # Drake world (x, y left)
            saved = self.ctx.Clone()
            self.onsets.append(Onset(n_next, strike, t_on, heading, saved, recs, recovery_band(ref, scn)))
            self._walk_ctx = saved
        self.walk_up_wall_s += _time.perf_counter() - wall0
        return self.onsets[k]

    def _clear_logs(self):
        for lg in self.wd.loggers.values():  # the fused diagram's loggers are row views of one sink
            getattr(lg, "sink", lg).FindMutableLog(self.ctx).Clear()

    def _stop_check(self, root_context):
        """The stop conditions of MODEL_SPEC §2.8 after every step (as :func:`walker.studies.walking.simulate_walk`)."""
        x = self.wd.plant.GetPositionsAndVelocities(self.wd.plant.GetMyContextFromRoot(root_context))
        R, p, _, _ = chain_kinematics(x, *self._chain)
        p_T = world_to_model(p[0])
        if not np.all(np.isfinite(p_T)):
            return f"simulation diverged at t = {root_context.get_time():.3f} s: non-finite trunk position"
        left, right = FOOT_ROWS
        return failure_reason(p_T, world_to_model(p[left]), world_to_model(p[right] + R[right] @ FOOT_COM), x[self._q_index])

    def _check_up(self):
        reason = self.wd.body.failure_reason(self.pc)
        if reason is not None:
            raise RuntimeError(f"the walk-up fell at t = {self.ctx.get_time():.2f} s before the onsets: {reason}")

    # -- trials
    def trial(self, k: int, direction, force_N: float, trace: bool = True, delay_s: float = 0.0) -> dict:
        """One push at onset ``k``: restore the onset's context, pulse, run to ``survive_s`` after the pulse.

        ``direction``: a name of :data:`~walker.body.perturbation.DIRECTIONS` or an angle [deg] from
        the heading toward the stance side (:func:`~walker.body.perturbation.push_direction_angle`).
        ``delay_s``: the pulse starts this long after the onset's heel strike (the paper's 0 by
        default; the tuner's random onset phase)."""
        on = self.onset(k)
        scn = self.scn
        if not 0.0 <= delay_s <= 60.0:
            raise ValueError(f"delay_s = {delay_s!r} is out of range: allowed [0, 60] s")
        wall0 = _time.perf_counter()
        self.ctx.SetTimeStateAndParametersFrom(on.context)
        if isinstance(direction, str):
            u = push_direction(direction, on.heading_W, on.leg)
        else:
            u = push_direction_angle(float(direction), on.heading_W, on.leg)
        self.wd.push.set_pulse(self.push_ctx, on.time_s + delay_s, scn.pulse_s, force_N * u)
        self.sim.Initialize()
        self._clear_logs()
        t_end = on.time_s + delay_s + scn.pulse_s + scn.survive_s
        reason = advance_monitored(self.sim, t_end, self._stop_check)
        t_stop = float(self.ctx.get_time())
        lg = self.wd.loggers
        t = lg["plant_state"].FindLog(self.ctx).sample_times().copy()
        x = lg["plant_state"].FindLog(self.ctx).data().T.copy()
        c = lg["contact"].FindLog(self.ctx).data().T.copy()
        ok = np.all(np.isfinite(x), axis=1)
        t, x, c = t[ok], x[ok], c[ok]
        survived = reason is None
        after = []
        if len(t) > 2:
            recs = step_records(self.wd.body, t, x, c, scn.walk.log_period_s, t_min=on.time_s)
            after = step_measures(on.records[-2:] + recs)
        rec = steps_to_recover(after, on.band, scn.recovery_hold_steps) if survived else None
        out = {
            "onset": k + 1, "onset_leg": on.leg, "onset_time_s": on.time_s, "direction": direction, "delay_s": float(delay_s),
            "force_N": float(force_N),
            "impulse_N_s": float(force_N * scn.pulse_s), "survived": survived,
            "fall_after_onset_s": None if survived else t_stop - on.time_s, "fall_reason": reason,
            "steps_after_onset": len(after), "steps_to_recover": rec, "wall_s": _time.perf_counter() - wall0,
        }
        if trace:
            out["trace"] = self._trace(t, x, on, u)
        return out

    def _trace(self, t, x, on: Onset, u_W) -> dict:
        """Every 10 ms: time since onset, trunk path and whole-body COM velocity in the onset's heading
        frame (forward, left) [m, m/s]."""
        plant = self.wd.plant
        pc = plant.CreateDefaultContext()
        step = max(int(round(0.01 / self.scn.walk.log_period_s)), 1)
        idx = np.arange(0, len(t), step)
        h = np.array([on.heading_W[0], on.heading_W[1], 0.0])
        left = np.array([-h[1], h[0], 0.0])
        iq = self.wd.body.trunk.floating_positions_start()
        p0 = None
        rows = []
        for i in idx:
            plant.SetPositionsAndVelocities(pc, x[i])
            v = plant.CalcCenterOfMassTranslationalVelocityInWorld(pc)
            p = x[i, iq + 4: iq + 7]
            p0 = p if p0 is None else p0
            d = p - p0
            rows.append([t[i] - on.time_s, d @ h, d @ left, v @ h, v @ left, v @ u_W])
        a = np.array(rows) if rows else np.zeros((0, 6))
        return {k: a[:, j].tolist() for j, k in enumerate(("t_s", "trunk_forward_m", "trunk_left_m", "com_v_forward_m_s",
                                                              "com_v_left_m_s", "com_v_push_m_s"))}

    def protocol(self, k: int, direction: str, progress=None) -> dict:
        """The threshold protocol (or the listed forces) at onset ``k`` in ``direction``."""
        scn = self.scn
        results = []

        def survives(f):
            r = self.trial(k, direction, f)
            results.append(r)
            if progress is not None:
                progress(r)
            return r["survived"]

        if scn.forces_N:
            for f in scn.forces_N:
                survives(f)
            stages = ["listed"] * len(results)
            ok = [r["force_N"] for r in results if r["survived"]]
            thr = max(ok) if ok else 0.0
            failed = sorted(r["force_N"] for r in results if not r["survived"] and r["force_N"] > thr)
            first_failed = failed[0] if failed else None
        else:
            thr, first_failed, log = threshold_search(survives, scn.start_force_N, scn.coarse_step_N, scn.fine_step_N,
                                                      scn.max_force_N)
            stages = [s for _, s, _ in log]
        for r, s in zip(results, stages):
            r["stage"] = s
        best = next((r for r in results if r["survived"] and r["force_N"] == thr), None)
        fail = next((r for r in results if not r["survived"] and r["force_N"] == first_failed), None)
        on = self.onsets[k]
        return {
            "onset": k + 1, "onset_leg": on.leg, "onset_time_s": on.time_s, "direction": direction,
            "max_force_survived_N": thr, "first_failed_N": first_failed,
            "steps_to_recover_at_max": None if best is None else best["steps_to_recover"],
            "band": on.band, "trace_survived": None if best is None else best["trace"],
            "trace_failed": None if fail is None else fail["trace"],
            "trials": [{kk: vv for kk, vv in r.items() if kk != "trace"} for r in results],
        }


# ------------------------------------------------------------------------ parallel jobs
_WORKER = {}


def _job(scn_yaml: str, k: int, direction: str) -> dict:
    """A worker's protocol job; the process keeps its walked-up simulator between jobs."""
    if _WORKER.get("key") != scn_yaml:
        _WORKER.clear()
        _WORKER["key"] = scn_yaml
        _WORKER["trials"] = PushTrials(load_scenario(PushScenario, scn_yaml))
    try:
        return _WORKER["trials"].protocol(k, direction)
    except RuntimeError as e:
        return {"onset": k + 1, "direction": direction, "error": str(e)}


def run_protocols(scn: PushScenario, workers: int = 1, log=sys.stderr) -> list:
    """Every (onset, direction) protocol; with ``workers`` > 1 in spawned processes (each walks up once)."""
    jobs = [(k, d) for k in range(scn.onsets) for d in scn.directions]
    out = []

    def note(r):
        n = len(out)
        if "error" in r:
            log.write(f"[{n}/{len(jobs)}] onset {r['onset']} {r['direction']}: {r['error']}\n")
        else:
            log.write(f"[{n}/{len(jobs)}] onset {r['onset']} ({r['onset_leg']} heel strike, t = {r['onset_time_s']:.2f} s) "
                      f"{r['direction']}: {r['max_force_survived_N']:g} N survived, first fall {r['first_failed_N']} N "
                      f"({len(r['trials'])} trials)\n")
        log.flush()

    if workers <= 1:
        pt = PushTrials(scn)

        def trial_note(r):
            log.write(f"  onset {r['onset']} {r['direction']} {r['force_N']:g} N: "
                      f"{'survived' if r['survived'] else 'fell ' + format(r['fall_after_onset_s'], '.2f') + ' s after onset'}"
                      f" ({r['wall_s']:.1f} s wall)\n")
            log.flush()

        for k, d in jobs:
            try:
                r = pt.protocol(k, d, progress=trial_note)
            except RuntimeError as e:
                r = {"onset": k + 1, "direction": d, "error": str(e)}
            out.append(r)
            note(r)
        return out
    text = dump_scenario(scn)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(_job, text, k, d) for k, d in jobs]
        for f in cf.as_completed(futs):
            out.append(f.result())
            note(out[-1])
    out.sort(key=lambda r: (r["onset"], scn.directions.index(r["direction"])))
    return out


# ------------------------------------------------------------------------ the study
DEFINITIONS = {
    "survived": "no stop condition of MODEL_SPEC §2.8 (trunk COM <= 1 m, left ankle or right foot COM >= 0.7 m, knee outside "
                "[5, 195] deg) and no simulation error from the onset until survive_s after the pulse ends",
    "lateral": "toward the side of the stance leg at onset (the leg whose heel strike starts the pulse); medial: toward the other side",
    "forward": "along the walking heading at onset (trunk COM displacement over the last stride)",
    "steps_to_recover": "j - 1 for the first step j after the onset heel strike from which every step (step length, width "
                        "and stride speed) stays inside mean +- max(recovery_sd SD, floor) of the reference steps before the onset, "
                        "with at least recovery_hold_steps such steps; null = not back inside within the trial",
    "max_force_survived_N": "minimum over onsets of the largest force survived (paper protocol: 50 N steps, then 5 N)",
}


def summarize(scn: PushScenario, protocols: list) -> dict:
    ok = [p for p in protocols if "error" not in p]
    by_dir = {d: [p for p in ok if p["direction"] == d] for d in scn.directions}
    agg = {d: over_onsets([p["max_force_survived_N"] for p in v]) for d, v in by_dir.items()}
    steps = {d: [p["steps_to_recover_at_max"] for p in v] for d, v in by_dir.items()}
    n_trials = sum(len(p["trials"]) for p in ok)
    meets = {d: (agg[d]["min"] is not None and agg[d]["min"] >= PAPER_N[d]) for d in scn.directions}
    return {
        "max_force_survived_N": {d: agg[d]["min"] for d in scn.directions},
        "median_force_survived_N": {d: agg[d]["median"] for d in scn.directions},
        "paper": {d: PAPER_N[d] for d in scn.directions},
        "fraction_of_paper_min": {d: None if agg[d]["min"] is None else agg[d]["min"] / PAPER_N[d] for d in scn.directions},
        "meets_paper_at_every_onset": meets,
        "steps_to_recover_at_max_survived": {
            d: {"per_onset": v, "median": (None if not [s for s in v if s is not None]
                                           else float(np.median([s for s in v if s is not None])))} for d, v in steps.items()},
        "per_onset": [{"onset": p["onset"], "leg": p["onset_leg"], "time_s": p["onset_time_s"], "direction": p["direction"],
                       "max_force_survived_N": p["max_force_survived_N"], "first_failed_N": p["first_failed_N"],
                       "steps_to_recover_at_max": p["steps_to_recover_at_max"], "n_trials": len(p["trials"])} for p in ok],
        "errors": [p for p in protocols if "error" in p],
        "n_onsets": scn.onsets, "n_trials": n_trials,
        "definitions": DEFINITIONS,
        "settings": {"pulse_s": scn.pulse_s, "survive_s": scn.survive_s, "walk_in_s": scn.walk_in_s,
                     "onset_spacing_steps": scn.onset_spacing_steps, "contact_solver": scn.walk.contact_solver,
                     "period_s": scn.walk.period_s, "force_distribution": scn.walk.force_distribution},
    }


_CSV = ("onset", "onset_leg", "onset_time_s", "direction", "stage", "force_N", "impulse_N_s", "survived", "fall_after_onset_s",
        "fall_reason", "steps_after_onset", "steps_to_recover", "wall_s")


def write_trials_csv(path: Path, protocols: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV, extrasaction="ignore")
        w.writeheader()
        for p in protocols:
            for r in p.get("trials", []):
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def run_push(scn: PushScenario, out_dir, *, workers: int = 1, log=sys.stderr) -> dict:
    """Run the study and write ``summary.json``, ``trials.csv``, ``push_<direction>.png``, ``scenario.yaml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    wall0 = _time.perf_counter()
    protocols = run_protocols(scn, workers=workers, log=log)
    summary = summarize(scn, protocols)
    summary["wall_s"] = _time.perf_counter() - wall0
    summary["workers"] = workers
    write_trials_csv(out / "trials.csv", protocols)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    for d in scn.directions:
        ps = [p for p in protocols if "error" not in p and p["direction"] == d]
        if ps:
            crit = min(ps, key=lambda p: p["max_force_survived_N"])  # the onset that sets the minimum
            plot_push(out / f"push_{d}.png", crit, PAPER_N[d], scn.pulse_s)
    return summary


def plot_push(path, protocol: dict, paper_N: float, pulse_s: float = 0.2):
    """Trunk path (top view, onset frame) and COM velocity along the push of the largest survived and
    the first failed push of one (onset, direction) protocol."""
    from .plots import _save, plt  # lazy: matplotlib (heavy) only where a figure is drawn, not in the workers

    fig, ax = plt.subplots(1, 3, figsize=(12, 3.6))
    d = protocol["direction"]
    for key, style, label in (("trace_survived", dict(color="tab:blue"), "survived {:g} N"),
                              ("trace_failed", dict(color="tab:red", ls="--"), "fell {:g} N")):
        tr = protocol.get(key)
        if not tr:
            continue
        F = protocol["max_force_survived_N"] if key == "trace_survived" else protocol["first_failed_N"]
        t = np.array(tr["t_s"])
        ax[0].plot(tr["trunk_forward_m"], tr["trunk_left_m"], **style, label=label.format(F))
        ax[1].plot(t, tr["com_v_push_m_s"], **style, label=label.format(F))
        ax[2].plot(t, tr["com_v_forward_m_s"], **style, label=label.format(F))
    ax[0].set_xlabel("trunk forward [m]")
    ax[0].set_ylabel("trunk left [m]")
    ax[0].set_title("trunk COM path (from the onset)")
    for a, what in ((ax[1], f"COM velocity along the push ({d}) [m/s]"), (ax[2], "COM forward velocity [m/s]")):
        a.axvspan(0.0, pulse_s, color="0.85", label="pulse")
        a.set_xlabel("time since onset [s]")
        a.set_ylabel(what)
    if protocol.get("trace_survived") or protocol.get("trace_failed"):
        ax[0].legend(fontsize=8)
        ax[1].legend(fontsize=8)
    return _save(fig, path, dpi=80, title=f"{d} push at onset {protocol['onset']} ({protocol['onset_leg']} heel strike, "
                                            f"t = {protocol['onset_time_s']:.2f} s): largest survived "
                                            f"{protocol['max_force_survived_N']:g} N (paper {paper_N:g} N)")


# ------------------------------------------------------------------------ command line
def scenario_from_args(args, schema=None, prefix: str = "walk.", extra=()):
    """Scenario of ``schema`` (default :class:`PushScenario`) from ``--params``, ``--scenario``, a command's own
    options as ``extra`` overrides (``(key, value)`` pairs) and ``--set`` (last, so it wins)."""
    overrides = [(prefix + k, float(v)) for k, v in load_params_file(args.params).items()]
    overrides += list(extra)
    if getattr(args, "direction", None):
        overrides.append(("directions", list(dict.fromkeys(args.direction))))
    if getattr(args, "onsets", None) is not None:
        overrides.append(("onsets", int(args.onsets)))
    overrides += list(args.set or [])
    return load_scenario(schema or PushScenario, args.scenario, overrides)


#: the most worker processes ``--workers`` may ask for
MAX_WORKERS = 8


def cli_scenario(args, command: str, schema=None, extra=()):
    """The scenario (:func:`scenario_from_args`) of ``walker COMMAND``, with ``--workers`` checked;
    None after a clear error on stderr (the caller exits with 2)."""
    try:
        scn = scenario_from_args(args, schema, extra=extra)
    except (ScenarioError, ValueError, OSError) as e:
        print(f"walker {command}: invalid scenario: {e}", file=sys.stderr)
        return None
    if not 1 <= args.workers <= MAX_WORKERS:
        print(f"walker {command}: --workers = {args.workers} is out of range: allowed [1, {MAX_WORKERS}]", file=sys.stderr)
        return None
    return scn


def run_cli(args) -> int:
    scn = cli_scenario(args, "push")
    if scn is None:
        return 2
    out = Path(args.out or "runs/push")
    s = run_push(scn, out, workers=args.workers)
    keys = ("max_force_survived_N", "median_force_survived_N", "paper", "meets_paper_at_every_onset",
            "steps_to_recover_at_max_survived", "n_trials", "errors")
    print(json.dumps(jsonable({k: s[k] for k in keys}), indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0 if not s["errors"] else 1
