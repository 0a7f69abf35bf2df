"""Obstacle avoidance (paper "Obstacle avoidance", eq. 24, Table 4, Fig. 6): stepping over and around a box.

Protocol
--------
1. **Reference (control) walk**: the walking model of ``walk`` from the spec's initial state, without
   obstacle, to the start of step ``step`` (FSM phase id 2·step: the contralateral heel strike that
   starts this leg's early swing; even steps swing the right leg, :mod:`walker.supraspinal.obstacle`),
   then on for ``after_s``. Its swing foot path is the "normal trajectory" of Fig. 6.
2. **Obstacle**: a box welded to the world (:mod:`walker.body.obstacles`), turned to the walking
   heading (trunk COM over the last stride before the step); along the heading at ``box_position`` (default midway) between the
   stance foot's ball at the step start and the lead (swing) foot's heel where it lands in the
   reference walk, across the heading on the lead foot's ball path there (ball = midpoint of the two
   ball spheres, §2.3). In this gait the swing foot sweeps past the stance foot, so the trail foot
   meets the box too: its next step is overridden as well (``trail``,
   :mod:`walker.supraspinal.obstacle`); stepping around, the trail foot passes on the side of the box
   its unobstructed path is on.

   * step over: ``height`` = the trial's size, ``over_depth_m`` deep, ``over_width_m`` wide, centred
     on the lead foot's path;
   * step around: ``width`` = the trial's size (across the heading), ``around_depth_m`` deep,
     ``around_height_m`` high (above the unobstructed foot's mid-swing height), centred on the swing
     foot's track, so the foot must move sideways by width/2 + 5 cm (half the ball width) to miss it.
3. **Trial**: the same diagram with the box and the eq. (24) override of step ``step``
   (h_o = size + ``margin_m``; medial or lateral for stepping around), started from the reference
   walk's state at the step start (identical to the reference until then: nothing touches the box
   earlier), run for ``after_s``.

Per trial: **cleared** = no contact force between any foot or shank and the box
(:class:`walker.body.obstacles.ObstacleContactMonitor`, Drake's contact results, every period) and
no fall (MODEL_SPEC §2.8 stop conditions, as ``walker push``) within ``after_s``; the touch (time,
body, peak force); the **minimum clearance** (smallest signed distance between a foot or shank box
and the obstacle; < 0 = penetration); the swing foot's ball **deviation** from the reference from
the step start to the swing foot's heel strike (vertical for step-over, medial-positive for
step-around; figure in the style of Fig. 6); **steps to recover**: as ``walker push`` (step length,
width and stride speed inside mean ± max(recovery_sd·SD, floor) of the ``reference_steps`` steps
before the obstacle step and the control walk's steps after it, the steps counted from the obstacle
step's start). The control walk's own
fate over the same window is reported beside it (the gait may fall for reasons unrelated to the
obstacle).

Sizes: ``heights_m`` (paper 15, 20, 25 cm) always, then ``height_step_m`` more until a trial fails
or ``max_height_m``; the same for ``widths_m`` (paper 5, 10 cm) on each side. Largest cleared =
the largest size of the ladder whose trial and every smaller one cleared.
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

from ..body.kinematics import FOOT_ROWS, chain_kinematics
from ..body.obstacles import ObstacleBox
from ..body.plant import FOOT_COM, failure_reason, world_to_model
from ..fused import C_FSM
from ..model.params import LEGS
from ..model.scenario import ScenarioError, dump_scenario, field, load_scenario
from ..supraspinal.obstacle import SIDES, eq24_targets, override_vector
from .push import cli_scenario, recovery_band, step_measures, step_records, steps_to_recover
from .reporting import advance_monitored, jsonable
from .walking import WalkScenario, make_simulator

#: the paper's results [m]: all of 15, 20, 25 cm stepped over, 5 and 10 cm around (both sides)
PAPER = {"over_m": 0.25, "around_m": 0.10, "heights_tested_m": [0.15, 0.20, 0.25], "widths_tested_m": [0.05, 0.10],
         "note": "largest sizes the paper tested, all avoided ('returns to the original gait within the subsequent step'); "
                 "no failure size reported"}
#: ball midpoint in the foot frame (§2.3: ball spheres at [0.16, −0.08, ±0.05])
BALL = np.array([0.16, -0.08, 0.0])
STRATEGIES = ("over", "around")


@dataclass
class ObstacleScenario:
    """Scenario of ``walker obstacle`` (every field bounded; see the module docstring)."""

    walk: WalkScenario = field(WalkScenario(), doc="the walking model (its duration_s is not used)")
    step: int = field(14, range=(2, 400), doc="the step that meets the obstacle (0 = the first right swing at t = 0; "
                                              "even = right leg, odd = left leg)")
    after_s: float = field(4.0, range=(0.6, 60.0), doc="simulated time from the step start (trial and control)")
    margin_m: float = field(0.05, range=(0.0, 0.3), doc="safety margin added to the size in h_o of eq. (24)")
    trail: bool = field(True, doc="override the trail leg's next step too (walker.supraspinal.obstacle: the feet's "
                                  "mid-swing paths overlap, so the trail foot meets the box as well)")
    strategies: list[str] = field(list(STRATEGIES), choices=STRATEGIES, doc="over = step over, around = step around")
    sides: list[str] = field(list(SIDES), choices=SIDES, doc="sides for stepping around")
    heights_m: list[float] = field([0.15, 0.20, 0.25], range=(0.01, 1.0), doc="heights always tried (paper 15/20/25 cm)")
    height_step_m: float = field(0.05, range=(0.0, 0.5), doc="then higher by this until a failure (0 = only heights_m)")
    max_height_m: float = field(0.60, range=(0.01, 1.0), doc="the ladder stops here")
    widths_m: list[float] = field([0.05, 0.10], range=(0.01, 1.0), doc="widths always tried (paper 5/10 cm)")
    width_step_m: float = field(0.05, range=(0.0, 0.5), doc="then wider by this until a failure (0 = only widths_m)")
    max_width_m: float = field(0.40, range=(0.01, 1.0), doc="the ladder stops here")
    box_position: float = field(0.5, range=(0.0, 1.0), doc="box centre between the stance ball at the step start (0) "
                                                          "and the lead heel's landing point (1), along the heading")
    over_depth_m: float = field(0.05, range=(0.01, 1.0), doc="step-over box: extent along the heading")
    over_width_m: float = field(0.25, range=(0.02, 1.0), doc="step-over box: extent across, centred on the swing track")
    around_depth_m: float = field(0.05, range=(0.01, 1.0), doc="step-around box: extent along the heading")
    around_height_m: float = field(0.20, range=(0.01, 1.0), doc="step-around box: height")
    reference_steps: int = field(8, range=(3, 50), doc="steps before the obstacle step that define the unperturbed gait")
    recovery_sd: float = field(3.0, range=(0.5, 10.0), doc="recovery band half-width in SDs of the reference steps")
    recovery_length_m: float = field(0.03, range=(0.0, 0.5), doc="smallest half-width of the step-length band")
    recovery_width_m: float = field(0.03, range=(0.0, 0.5), doc="smallest half-width of the step-width band")
    recovery_speed_m_s: float = field(0.05, range=(0.0, 1.0), doc="smallest half-width of the speed band")
    recovery_hold_steps: int = field(2, range=(1, 20), doc="in-band steps needed at the end of a trial to count as recovered")

    def check(self):
        if not self.strategies:
            raise ScenarioError("strategies: give at least one of " + ", ".join(STRATEGIES))
        if "around" in self.strategies and not self.sides:
            raise ScenarioError("sides: give at least one of " + ", ".join(SIDES))
        if self.step < self.reference_steps // 2 + 3:
            raise ScenarioError(f"step = {self.step}: needs at least {self.reference_steps // 2 + 3} (reference_steps = "
                                f"{self.reference_steps} steps before it, after the start-up)")


def ladder(listed, step: float, maximum: float) -> list:
    """The sizes of one ladder: ``listed`` (sorted), then ``+step`` beyond the largest up to ``maximum``."""
    sizes = sorted(float(v) for v in listed if v <= maximum + 1e-9)
    if step > 0:
        s = (sizes[-1] if sizes else 0.0) + step
        while s <= maximum + 1e-9:
            sizes.append(round(s, 6))
            s += step
    return sizes


def largest_cleared(trials: list, key: str = "cleared"):
    """The largest size whose trial and every smaller trial cleared (``key``: ``cleared`` or
    ``lead_cleared``; None if the smallest failed)."""
    best = None
    for r in sorted(trials, key=lambda r: r["size_m"]):
        if not r[key]:
            break
        best = r["size_m"]
    return best


# ------------------------------------------------------------------------ kinematics helpers
def _phase_id(wd, ctx) -> float:
    if hasattr(wd, "fsm"):  # block diagram
        return float(wd.fsm.GetMyContextFromRoot(ctx).get_discrete_state(0).get_value()[2])
    return float(wd.controller.state(wd.controller.GetMyContextFromRoot(ctx))[C_FSM + 2])


def ball_paths(body, x: np.ndarray) -> np.ndarray:
    """(T, 2, 3) ball midpoints of the left and right foot, model axes [m], from plant states (T, nq + nv)."""
    chain = body.chain_constants()
    out = np.empty((len(x), 2, 3))
    for i, xi in enumerate(x):
        R, p, _, _ = chain_kinematics(xi, *chain)
        for k, row in enumerate(FOOT_ROWS):
            out[i, k] = world_to_model(p[row] + R[row] @ BALL)
    return out


def _logs(wd, ctx):
    lg = wd.loggers
    t = lg["plant_state"].FindLog(ctx).sample_times().copy()
    x = lg["plant_state"].FindLog(ctx).data().T.copy()
    c = lg["contact"].FindLog(ctx).data().T.copy()
    ok = np.all(np.isfinite(x), axis=1)
    return t[ok], x[ok], c[ok]


def _clear_logs(wd, ctx):
    for lg in wd.loggers.values():
        getattr(lg, "sink", lg).FindMutableLog(ctx).Clear()


def _stop_check_of(wd):
    chain, q_index = wd.body.chain_constants(), np.asarray(wd.body.q_joint_index)

    def check(root_context):
        x = wd.plant.GetPositionsAndVelocities(wd.plant.GetMyContextFromRoot(root_context))
        R, p, _, _ = chain_kinematics(x, *chain)
        p_T = world_to_model(p[0])
        if not np.all(np.isfinite(p_T)):
            return f"simulation diverged at t = {root_context.get_time():.3f} s: non-finite trunk position"
        left, right = FOOT_ROWS
        return failure_reason(p_T, world_to_model(p[left]), world_to_model(p[right] + R[right] @ FOOT_COM), x[q_index])

    return check


def _copy_states(src_wd, src_ctx, dst_wd, dst_ctx) -> None:
    """Every subsystem state of ``src`` into the same-named subsystem of ``dst`` (same controller; ``dst``
    may have more, stateless, systems: the obstacle monitor), and the time."""
    dst_ctx.SetTime(src_ctx.get_time())
    for sys_ in src_wd.diagram.GetSystems():
        s = sys_.GetMyContextFromRoot(src_ctx)
        if s.num_total_states() == 0:
            continue
        d = dst_wd.diagram.GetSubsystemByName(sys_.get_name()).GetMyMutableContextFromRoot(dst_ctx)
        if s.num_continuous_states():
            d.SetContinuousState(s.get_continuous_state_vector().CopyToVector())
        for i in range(s.num_discrete_state_groups()):
            d.SetDiscreteState(i, s.get_discrete_state(i).get_value())
        for i in range(s.num_abstract_states()):
            d.get_mutable_abstract_state(i).SetFrom(s.get_abstract_state(i))


def _unit_heading(records) -> np.ndarray:
    """Walking direction (model x, z) from the trunk over the last stride of ``records`` (step_records)."""
    d = records[-1][2] - records[-3][2]
    return d / np.hypot(*d)


# ------------------------------------------------------------------------ trials
class ObstacleTrials:
    """One reference walk (walked once per process) and obstacle trials started from its state at the step."""

    def __init__(self, scn: ObstacleScenario):
        self.scn = scn
        wall0 = _time.perf_counter()
        self.wd, self.sim = make_simulator(scn.walk)
        self.ctx = self.sim.get_mutable_context()
        self.period = scn.walk.period_s
        self.swing_leg = "right" if scn.step % 2 == 0 else "left"
        self.error = None
        try:
            self._walk_reference()
        except RuntimeError as e:
            self.error = str(e)
        self.reference_wall_s = _time.perf_counter() - wall0

    def _walk_reference(self):
        scn, wd = self.scn, self.wd
        target = 2.0 * scn.step

        def at_step(root_context):
            return "step" if _phase_id(wd, root_context) >= target - 0.5 else None

        stop = _stop_check_of(wd)

        def check(root_context):
            return stop(root_context) or at_step(root_context)

        reason = advance_monitored(self.sim, 0.5 * scn.step + 60.0, check)
        if reason != "step":
            raise RuntimeError(f"the reference walk did not reach step {scn.step}: {reason}")
        self.t_step = float(self.ctx.get_time())
        self.start = self.ctx.Clone()
        t, x, c = _logs(wd, self.ctx)
        recs = step_records(wd.body, t, x, c, scn.walk.log_period_s)
        recs = [r for r in recs if r[0] < self.t_step - 0.05]
        kin = wd.body.forward_kinematics(wd.plant.GetMyContextFromRoot(self.ctx))
        stance = "left" if self.swing_leg == "right" else "right"
        recs.append((self.t_step, stance, kin.p_trunk[[0, 2]], kin.p_ankle[0][[0, 2]], kin.p_ankle[1][[0, 2]]))
        self.records = recs
        ref = step_measures(recs)[-scn.reference_steps:]
        if len(ref) < 3:
            raise RuntimeError(f"fewer than 3 steps before step {scn.step}; raise step")
        self.heading = _unit_heading(recs)
        # the control walk: on from the step without obstacle
        _clear_logs(wd, self.ctx)
        reason = advance_monitored(self.sim, self.t_step + scn.after_s, stop)
        # "normal" = the unobstructed gait: the reference steps before the step and the control walk's
        # steps after it (a 3-SD band of the steps before alone excludes some of the control's own steps)
        self.band = None
        control = self._outcome(wd, self.ctx, reason)
        self.band = recovery_band(ref + control["step_measures"], scn)
        self.control = self._outcome(wd, self.ctx, reason)
        tc, xc = self.control["t"], self.control["x"]
        both = ball_paths(wd.body, xc)
        k = LEGS.index(self.swing_leg)
        balls = both[:, k]
        self.control_ball = (tc, balls)
        self._place(tc, both, self.control["c"], k)

    def _place(self, t, balls, contact, k):
        """Where the box goes (module docstring) and on which side the trail foot passes it, from the
        control walk: along the heading at box_position between the stance ball at the step start and the lead
        heel at its landing; across, on the lead ball's path there."""
        h = self.heading
        left = np.array([h[1], -h[0]])  # model (x, z), z right: the walker's left
        along = lambda p: p[..., [0, 2]] @ h  # noqa: E731
        across = lambda p: p[..., [0, 2]] @ left  # noqa: E731
        rel = t - self.t_step
        lands = np.nonzero((contact[:, k] > 0.5) & (rel > 0.1))[0]
        i_land = int(lands[0]) if len(lands) else len(t) - 1
        s_stance = along(balls[0, 1 - k])
        s_heel = along(balls[i_land, k]) - 0.2  # heel = ball - foot length (§2.3)
        s_box = s_stance + self.scn.box_position * (s_heel - s_stance)
        lead_s, lead_l = along(balls[:i_land + 1, k]), across(balls[:i_land + 1, k])
        j = int(np.clip(np.searchsorted(lead_s, s_box), 0, len(lead_s) - 1))
        l_box = float(lead_l[j])
        # the trail foot's unobstructed path at the box: its swing after the lead landing
        trail_s, trail_l = along(balls[i_land:, 1 - k]), across(balls[i_land:, 1 - k])
        jt = int(np.clip(np.searchsorted(trail_s, s_box), 0, max(len(trail_s) - 1, 0)))
        self.trail_across_m = float(trail_l[jt] - l_box) if len(trail_s) else 0.0
        p = s_box * h + l_box * left  # model (x, z)
        self.mid = np.array([p[0], 0.0, p[1]])
        self.box_along_m = {"stance_ball": float(s_stance), "lead_heel_landing": float(s_heel), "box": float(s_box)}

    def trail_side(self, lead_side: str) -> str:
        """Stepping around: the trail foot passes on the side of the box its unobstructed path is on
        (medial/lateral of the TRAIL leg); the lead's side is the trial's."""
        trail = "left" if self.swing_leg == "right" else "right"
        on_left = self.trail_across_m > 0.0
        return ("lateral" if on_left else "medial") if trail == "left" else ("medial" if on_left else "lateral")

    def _early_s(self):
        return 0.6 * self.scn.walk.step_duration_s

    def _outcome(self, wd, ctx, reason) -> dict:
        t, x, c = _logs(wd, ctx)
        after = []
        if len(t) > 2:
            recs = step_records(wd.body, t, x, c, self.scn.walk.log_period_s, t_min=self.t_step + 0.05)
            after = step_measures(self.records[-2:] + recs)
        fell = reason is not None
        return {"t": t, "x": x, "c": c, "fell": fell, "fall_reason": reason,
                "fall_after_step_s": float(ctx.get_time() - self.t_step) if fell else None,
                "steps_after": len(after),
                "steps_to_recover": (None if fell or self.band is None
                                     else steps_to_recover(after, self.band, self.scn.recovery_hold_steps)),
                "step_measures": after}

    def box(self, strategy: str, size: float) -> ObstacleBox:
        """The obstacle of one trial (module docstring), in model axes."""
        scn = self.scn
        hx, hz = self.heading
        yaw = float(np.arctan2(-hz, hx))
        if strategy == "over":
            return ObstacleBox(float(self.mid[0]), float(self.mid[2]), scn.over_depth_m, float(size), scn.over_width_m, yaw)
        return ObstacleBox(float(self.mid[0]), float(self.mid[2]), scn.around_depth_m, scn.around_height_m, float(size), yaw)

    def medial_unit(self) -> np.ndarray:
        """Model (x, z) unit vector toward the midline for the swing leg (left of heading for the right leg)."""
        hx, hz = self.heading
        left = np.array([hz, -hx])  # model z is right: left of (hx, hz) is (hz, -hx)
        return left if self.swing_leg == "right" else -left

    def trial(self, strategy: str, size: float, side: str = "medial") -> dict:
        if self.error is not None:
            raise RuntimeError(self.error)
        scn = self.scn
        wall0 = _time.perf_counter()
        h_o = float(size) + scn.margin_m
        ov = override_vector(scn.step, strategy, h_o, side, trail=scn.trail,
                             trail_side=self.trail_side(side) if strategy == "around" else None)
        box = self.box(strategy, size)
        wd, sim = make_simulator(scn.walk, obstacle_override=ov, obstacles=[box])
        ctx = sim.get_mutable_context()
        _copy_states(self.wd, self.start, wd, ctx)
        sim.Initialize()
        _clear_logs(wd, ctx)
        wd.obstacle_monitor.reset(self.t_step)
        reason = advance_monitored(sim, self.t_step + scn.after_s, _stop_check_of(wd))
        out = self._outcome(wd, ctx, reason)
        touch = wd.obstacle_monitor.summary()
        dev = self._deviation(wd, out, strategy)
        r = {
            "strategy": strategy, "side": side if strategy == "around" else None, "size_m": float(size), "h_o_m": h_o,
            "trail_side": (self.trail_side(side) if strategy == "around" else None) if scn.trail else None,
            "targets_rad": {k: (None if np.isnan(v) else float(v)) for k, v in
                            zip(("hip_pitch", "hip_roll", "knee", "ankle"), eq24_targets(strategy, h_o, side))},
            "cleared": (not touch["touched"]) and not out["fell"], "touched": touch["touched"],
            "lead_cleared": not any(p.startswith(self.swing_leg) for p in touch["parts_touched"]),
            "trail_touched": any(not p.startswith(self.swing_leg) for p in touch["parts_touched"]),
            "first_touch_after_step_s": None if touch["first_touch_s"] is None else touch["first_touch_s"] - self.t_step,
            "touch_part": touch["peak_part"], "peak_force_N": touch["peak_force_N"], "parts_touched": touch["parts_touched"],
            "min_clearance_m": touch["min_clearance_m"], "min_clearance_part": touch["min_clearance_part"],
            "fell": out["fell"], "fall_reason": out["fall_reason"], "fall_after_step_s": out["fall_after_step_s"],
            "steps_to_recover": out["steps_to_recover"], "steps_after": out["steps_after"],
            "control_fell": self.control["fell"], "control_steps_to_recover": self.control["steps_to_recover"],
            "peak_deviation_m": dev["peak_m"], "swing_s": dev["swing_s"],
            "box": {"x_m": box.x, "z_m": box.z, "depth_m": box.depth, "height_m": box.height, "width_m": box.width,
                    "yaw_rad": box.yaw},
            "wall_s": _time.perf_counter() - wall0,
        }
        r["trace"] = dev["trace"]
        return r

    def _deviation(self, wd, out, strategy) -> dict:
        """Swing ball minus reference ball from the step start to the swing foot's heel strike (trial's)."""
        k = LEGS.index(self.swing_leg)
        t, x, c = out["t"], out["x"], out["c"]
        tc, bc = self.control_ball
        n = min(len(t), len(tc))
        if n < 2:
            return {"peak_m": None, "swing_s": None, "trace": {"t_s": [], "deviation_m": [], "height_m": [], "ref_height_m": []}}
        # the swing foot's heel strike: first contact of the swing foot after 0.1 s
        rel = t[:n] - self.t_step
        on = np.nonzero((c[:n, k] > 0.5) & (rel > 0.1))[0]
        end = int(on[0]) if len(on) else n - 1
        step_i = max(int(round(0.005 / self.scn.walk.log_period_s)), 1)
        idx = np.arange(0, end + 1, step_i)
        b = ball_paths(wd.body, x[idx])[:, k]
        bref = bc[idx]
        if strategy == "over":
            d = b[:, 1] - bref[:, 1]
        else:
            d = (b[:, [0, 2]] - bref[:, [0, 2]]) @ self.medial_unit()
        return {"peak_m": float(d[np.argmax(np.abs(d))]) if len(d) else None, "swing_s": float(rel[end]),
                "trace": {"t_s": rel[idx].tolist(), "deviation_m": d.tolist(), "height_m": b[:, 1].tolist(),
                          "ref_height_m": bref[:, 1].tolist()}}

    def ladder(self, strategy: str, side: str | None = None, progress=None) -> dict:
        scn = self.scn
        if strategy == "over":
            sizes = ladder(scn.heights_m, scn.height_step_m, scn.max_height_m)
            listed = set(round(v, 6) for v in scn.heights_m)
        else:
            sizes = ladder(scn.widths_m, scn.width_step_m, scn.max_width_m)
            listed = set(round(v, 6) for v in scn.widths_m)
        trials = []
        for s in sizes:
            if trials and round(s, 6) not in listed and not all(r["lead_cleared"] for r in trials):
                break  # beyond the listed sizes only while the lead limb cleared every size
            r = self.trial(strategy, s, side or "medial")
            trials.append(r)
            if progress is not None:
                progress(r)
        return {"strategy": strategy, "side": side, "trials": trials, "largest_cleared_m": largest_cleared(trials),
                "largest_lead_cleared_m": largest_cleared(trials, "lead_cleared")}


# ------------------------------------------------------------------------ parallel jobs
_WORKER = {}


def _jobs(scn: ObstacleScenario) -> list:
    out = []
    if "over" in scn.strategies:
        out.append(("over", None))
    if "around" in scn.strategies:
        out += [("around", s) for s in scn.sides]
    return out


def _job(scn_yaml: str, strategy: str, side) -> dict:
    if _WORKER.get("key") != scn_yaml:
        _WORKER.clear()
        _WORKER["key"] = scn_yaml
        _WORKER["trials"] = ObstacleTrials(load_scenario(ObstacleScenario, scn_yaml))
    tr = _WORKER["trials"]

    def note(r):
        sys.stderr.write(f"  {_label(r)}\n")
        sys.stderr.flush()

    try:
        res = tr.ladder(strategy, side, progress=note)
    except RuntimeError as e:
        return {"strategy": strategy, "side": side, "error": str(e)}
    res["reference"] = _reference_info(tr)
    return res


def _label(r) -> str:
    what = "over" if r["strategy"] == "over" else f"around ({r['side']})"
    state = "cleared" if r["cleared"] else ("touched " + ",".join(r["parts_touched"]) + f" (peak {r['peak_force_N']:.0f} N "
                                            f"{r['touch_part']})" if r["touched"] else "")
    if r["fell"]:
        state += f" fell {r['fall_after_step_s']:.2f} s after the step"
    mc = r["min_clearance_m"]
    return (f"{what} {100 * r['size_m']:.0f} cm: {state.strip()}; min clearance "
            f"{'n/a' if mc is None else format(100 * mc, '.1f') + ' cm'}, peak deviation "
            f"{'n/a' if r['peak_deviation_m'] is None else format(100 * r['peak_deviation_m'], '.1f') + ' cm'} "
            f"({r['wall_s']:.0f} s wall)")


def _reference_info(tr: ObstacleTrials) -> dict:
    return {"step": tr.scn.step, "swing_leg": tr.swing_leg, "step_start_s": tr.t_step,
            "heading_model_xz": tr.heading.tolist(), "box_centre_model_xz_m": tr.mid[[0, 2]].tolist(),
            "box_along_heading_m": tr.box_along_m, "trail_path_left_of_box_centre_m": tr.trail_across_m,
            "control_fell": tr.control["fell"], "control_fall_reason": tr.control["fall_reason"],
            "control_steps_to_recover": tr.control["steps_to_recover"], "band": tr.band,
            "control_trace": {"t_s": (tr.control_ball[0] - tr.t_step)[::5].tolist(),
                              "ball_height_m": tr.control_ball[1][::5, 1].tolist()}}


def run_ladders(scn: ObstacleScenario, workers: int = 1, log=sys.stderr) -> list:
    jobs = _jobs(scn)
    out = []

    def note(r):
        if "error" in r:
            log.write(f"[{len(out)}/{len(jobs)}] {r['strategy']} {r['side'] or ''}: {r['error']}\n")
        else:
            log.write(f"[{len(out)}/{len(jobs)}] {r['strategy']} {r['side'] or ''}: largest cleared "
                      f"{r['largest_cleared_m']} m, by the lead limb {r['largest_lead_cleared_m']} m ({len(r['trials'])} trials)\n")
        log.flush()

    if workers <= 1:
        tr = ObstacleTrials(scn)
        for strategy, side in jobs:
            try:
                r = tr.ladder(strategy, side, progress=lambda r: (log.write(f"  {_label(r)}\n"), log.flush()))
                r["reference"] = _reference_info(tr)
            except RuntimeError as e:
                r = {"strategy": strategy, "side": side, "error": str(e)}
            out.append(r)
            note(r)
        return out
    text = dump_scenario(scn)
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(_job, text, s, d) for s, d in jobs]
        for f in cf.as_completed(futs):
            out.append(f.result())
            note(out[-1])
    out.sort(key=lambda r: jobs.index((r["strategy"], r["side"])))
    return out


# ------------------------------------------------------------------------ the study
DEFINITIONS = {
    "cleared": "no contact force between a foot or shank and the box (Drake contact results, every period) and no stop "
               "condition of MODEL_SPEC §2.8 within after_s of the step start",
    "min_clearance_m": "smallest signed distance between a foot/shank collision box and the obstacle during the trial "
                       "(< 0 = penetration, i.e. a touch)",
    "peak_deviation_m": "largest |swing ball - reference ball| from the step start to the swing heel strike, with its sign: "
                        "vertical (up +) for step-over, medial (+) / lateral (-) for step-around",
    "steps_to_recover": "as walker push: j - 1 for the first step j after the obstacle step's start from which every step "
                        "(length, width, stride speed) is in mean +- max(recovery_sd SD, floor) of the unobstructed steps (the "
                        "reference_steps before the obstacle step and the control walk's steps after it); null = not back "
                        "within after_s (or fell)",
    "largest_cleared": "largest size of the ladder whose trial and every smaller one cleared (max_*_cleared_m)",
    "lead_cleared": "no touch by the lead (scheduled) leg's foot or shank, whatever the trail leg did and whether or not "
                    "the walker fell later (max_*_cleared_lead_limb_m: the paper's Fig. 6 measures only the lead foot and "
                    "its model had no collision geometry); the ladder goes on above the listed sizes while the lead cleared",
    "medial": "eq. (24) with +h_o on hip roll (adduction, toward the stance leg); lateral: -h_o (abduction)",
}


def summarize(scn: ObstacleScenario, ladders: list) -> dict:
    def strip(r):
        return {k: v for k, v in r.items() if k != "trace"}

    ok = [L for L in ladders if "error" not in L]
    over = [L for L in ok if L["strategy"] == "over"]
    around = {L["side"]: L for L in ok if L["strategy"] == "around"}
    ref = ok[0]["reference"] if ok else None
    return {
        "step_over": [strip(r) for L in over for r in L["trials"]],
        "step_around": [strip(r) for L in around.values() for r in L["trials"]],
        "max_height_cleared_m": over[0]["largest_cleared_m"] if over else None,
        "max_width_cleared_m": {s: (around[s]["largest_cleared_m"] if s in around else None) for s in SIDES},
        "max_height_cleared_lead_limb_m": over[0]["largest_lead_cleared_m"] if over else None,
        "max_width_cleared_lead_limb_m": {s: (around[s]["largest_lead_cleared_m"] if s in around else None) for s in SIDES},
        "paper": PAPER,
        "reference": None if ref is None else {k: v for k, v in ref.items() if k != "control_trace"},
        "errors": [L for L in ladders if "error" in L],
        "definitions": DEFINITIONS,
        "settings": {"step": scn.step, "trail": scn.trail, "margin_m": scn.margin_m, "after_s": scn.after_s, "controller": scn.walk.controller,
                     "contact_solver": scn.walk.contact_solver, "period_s": scn.walk.period_s,
                     "over_box_m": {"depth": scn.over_depth_m, "width": scn.over_width_m},
                     "around_box_m": {"depth": scn.around_depth_m, "height": scn.around_height_m}},
    }


_CSV = ("strategy", "side", "trail_side", "size_m", "h_o_m", "cleared", "lead_cleared", "trail_touched", "touched", "touch_part", "peak_force_N", "first_touch_after_step_s",
        "min_clearance_m", "min_clearance_part", "peak_deviation_m", "fell", "fall_after_step_s", "fall_reason",
        "steps_to_recover", "control_fell", "control_steps_to_recover", "wall_s")


def write_trials_csv(path: Path, ladders: list) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_CSV, extrasaction="ignore")
        w.writeheader()
        for L in ladders:
            for r in L.get("trials", []):
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def plot_fig6(path, ladders: list, early_s: float = 0.3):
    """Paper Fig. 6 style: (A) vertical deviation of the swing ball from the unobstructed path when
    stepping over, per height; (B) medial(+)/lateral(−) deviation when stepping around, per width."""
    from .plots import _save, plt  # lazy: matplotlib (heavy) only where a figure is drawn, not in the workers

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    cmap = plt.get_cmap("viridis")
    for L in ladders:
        if "error" in L:
            continue
        trials = L["trials"]
        for j, r in enumerate(trials):
            tr = r["trace"]
            if not tr["t_s"]:
                continue
            col = cmap(j / max(len(trials) - 1, 1))
            ls = "-" if r["lead_cleared"] else ":"
            note = "lead touched" if not r["lead_cleared"] else "trail touched" if r["trail_touched"] else ""
            note = ", ".join([n for n in (note, "fell" if r["fell"] else "") if n])
            lab = f"{100 * r['size_m']:.0f} cm" + (f" ({note})" if note else "")
            if L["strategy"] == "over":
                ax[0].plot(tr["t_s"], 100 * np.array(tr["deviation_m"]), color=col, ls=ls, label=lab)
                ax[1].plot(tr["t_s"], 100 * np.array(tr["height_m"]), color=col, ls=ls, label=lab)
            else:
                style = dict(color=col, ls=ls if L["side"] == "medial" else "--" if r["lead_cleared"] else ":")
                ax[2].plot(tr["t_s"], 100 * np.array(tr["deviation_m"]), **style, label=f"{L['side']} {lab}")
    ref = next((L["reference"] for L in ladders if L.get("reference")), None)
    if ref is not None:
        tr = ref["control_trace"]
        t = np.array(tr["t_s"])
        keep = t <= max((r["swing_s"] or 0.0) for L in ladders if "trials" in L for r in L["trials"]) + 0.02
        ax[1].plot(t[keep], 100 * np.array(tr["ball_height_m"])[keep], color="k", lw=1.5, label="no obstacle")
    ax[0].set_title("A: step over, vertical deviation")
    ax[0].set_ylabel("ball height - unobstructed [cm]")
    ax[1].set_title("swing ball height")
    ax[1].set_ylabel("ball height [cm]")
    ax[2].set_title("B: step around, medial (+) / lateral (-) deviation")
    ax[2].set_ylabel("ball medial deviation [cm]")
    for a in ax:
        a.set_xlabel("time from toe-off (step start) [s]")
        a.axvline(early_s, color="0.7", lw=0.8)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=7)
    return _save(fig, path, dpi=80, title="Obstacle avoidance (paper Fig. 6): ball of the lead swing foot; dotted = the lead "
                                          "limb touched the box; grey line = mid-swing (override ends)")


def run_obstacle(scn: ObstacleScenario, out_dir, *, workers: int = 1, log=sys.stderr) -> dict:
    """Run the study; write ``summary.json``, ``trials.csv``, ``traces.json``, ``obstacle_fig6.png``, ``scenario.yaml``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dump_scenario(scn, out / "scenario.yaml")
    wall0 = _time.perf_counter()
    ladders = run_ladders(scn, workers=workers, log=log)
    summary = summarize(scn, ladders)
    summary["wall_s"] = _time.perf_counter() - wall0
    summary["workers"] = workers
    write_trials_csv(out / "trials.csv", ladders)
    (out / "summary.json").write_text(json.dumps(jsonable(summary), indent=2))
    # the swing-foot traces of every trial (5-ms samples) and of the control walk: the figure's data
    traces = [{"strategy": L["strategy"], "side": L["side"], "reference": L.get("reference"),
               "trials": [{k: r[k] for k in ("size_m", "cleared", "lead_cleared", "trail_touched", "fell", "swing_s", "trace")}
                          for r in L.get("trials", [])]} for L in ladders if "error" not in L]
    (out / "traces.json").write_text(json.dumps(jsonable(traces)))
    if traces:
        plot_fig6(out / "obstacle_fig6.png", traces, 0.6 * scn.walk.step_duration_s)
    return summary


def replot(out_dir) -> Path:
    """Redraw ``obstacle_fig6.png`` of a finished run from its ``traces.json`` and ``scenario.yaml``."""
    out = Path(out_dir)
    scn = load_scenario(ObstacleScenario, out / "scenario.yaml")
    return plot_fig6(out / "obstacle_fig6.png", json.loads((out / "traces.json").read_text()), 0.6 * scn.walk.step_duration_s)


def run_cli(args) -> int:
    extra = [("strategies", list(dict.fromkeys(args.strategy)))] if getattr(args, "strategy", None) else []
    scn = cli_scenario(args, "obstacle", ObstacleScenario, extra)
    if scn is None:
        return 2
    out = Path(args.out or "runs/obstacle")
    s = run_obstacle(scn, out, workers=args.workers)
    keys = ("max_height_cleared_m", "max_width_cleared_m", "paper", "errors")
    print(json.dumps(jsonable({k: s[k] for k in keys}), indent=2))
    print(f"wrote {out}/", file=sys.stderr)
    return 0 if not s["errors"] else 1
