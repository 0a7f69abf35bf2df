"""What ``walker tune`` minimises: the paper's walking cost and a cheap reaching objective.

An :class:`Objective` knows its scenario schema (a typed dataclass of
:mod:`walker.model.scenario`), its named parameter groups and how to evaluate one scenario::

    objective.evaluate(scenario) -> EvalResult(cost, fell, fall_time, info)

It is pickled to every worker together with a plain scenario instance, so it holds
nothing but its (typed, YAML-able) cost configuration ``objective.config``. The
registry :data:`OBJECTIVES` maps a name to its class (any other :class:`Objective` subclass is
named by its import path ``package.module:Class``, :func:`objective_class`; the tests' analytic
objective with scripted faults is ``tests.tuning_objectives:QuadraticObjective``):

* ``walking`` (:class:`WalkingObjective`) -- paper eq. 22-23, on
  ``walker.studies.walking`` (imported lazily; its contract is in the class docstring);
* ``reach`` (:class:`ReachObjective`) -- nRMSE of a short fixed-trunk reaching study
  (:mod:`walker.studies.reaching`): a real Drake simulation of about a second, for tests
  and throughput benchmarks.

The paper's cost (Ramadan et al. 2022, "Parameters and tuning", eq. 22)

.. math::

    J = \\begin{cases} 2c_0 - x_\\mathrm{fall} & \\text{if the model falls} \\\\
                      c_0 + d_\\mathrm{steady} & \\text{otherwise} \\end{cases}, \\qquad c_0 = 10^3

is the pure function :func:`paper_cost`; ``d_steady`` (eq. 23, MODEL_SPEC §7.4 "CMA Data")
is :func:`d_steady`. Every failed evaluation (exception, NaN cost, time limit, dead worker)
gets :attr:`Objective.fail_cost` = 2c₀, the cost of a fall at x = 0.
"""

import dataclasses
import importlib
import math
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np

from ..body.kinematics import ankle_positions
from ..model.names import CONTACT_SOLVERS, DIRECTION_ANGLE_DEG, PAPER_PUSH_N, PUSH_DIRECTIONS
from ..model.params import PARAM_GROUPS
from ..model.scenario import ScenarioError, field
from ..studies import analysis
from ..studies.gait_analysis import mean_stride
from ..studies.human_reference import DEFAULT_REFERENCE, REFERENCES, human_reference

#: paper eq. 22 normalisation constant c₀
C0 = 1e3
#: the cost of any failed evaluation: a fall after 0 m
FAIL_COST = 2 * C0
#: marker order of MODEL_SPEC §7.4 ("CMA Data"); positions are taken relative to ``Ball_R``
MARKERS = ("Ball_R", "ankle_R", "hip_R", "trunk_COM", "hip_L", "Ball_L", "ankle_L")
#: paper eq. 23 sums over j = n-2 … n: three intervals between the last four left heel strikes
STEADY_INTERVALS = 3
#: walker's choice (the paper is silent): each interval missing from d_steady because the model
#: took fewer left steps than needed (e.g. it stood still) costs this many metres, so that
#: standing (c0 + 3 x 50) ranks between every steady gait and every fall
MISSING_INTERVAL_M = 50.0


# ------------------------------------------------------------------ the paper's cost
def d_steady(marker_samples, intervals: int = STEADY_INTERVALS, norm: str = "abs") -> float:
    """Steadiness of the gait, paper eq. 23 / MODEL_SPEC §7.4.

    .. math::

        d_\\mathrm{steady} = \\sum_{j=n-m+1}^{n} \\sum_{i} \\lvert p_i(\\mathrm{HS}_j) - p_i(\\mathrm{HS}_{j-1}) \\rvert,
        \\qquad p_i = x_i - x_\\mathrm{Ball\\_R}

    Args:
        marker_samples: (k, 7, 3) marker positions [m] at the k left heel strikes, in the
            order of :data:`MARKERS` (world or any frame; they are taken relative to marker 0,
            ``Ball_R``, here, so already-relative samples give the same value).
        intervals: m, the number of most recent heel-strike intervals summed (paper: 3);
            fewer are used if fewer than m + 1 samples exist.
        norm: ``"abs"`` sums the absolute coordinate differences (Σ|Δ| as the "CMA Data"
            block does element-wise); ``"euclidean"`` sums the 3-D distances per marker.

    Returns:
        d_steady [m]; 0 for fewer than two samples.
    """
    p = np.asarray(marker_samples, float)
    if p.ndim != 3 or p.shape[1:] != (len(MARKERS), 3):
        raise ValueError(f"marker samples must have shape (k, {len(MARKERS)}, 3), got {p.shape}")
    if norm not in ("abs", "euclidean"):
        raise ValueError(f"norm must be 'abs' or 'euclidean', got {norm!r}")
    rel = p - p[:, :1, :]
    m = min(int(intervals), len(rel) - 1)
    if m <= 0:
        return 0.0
    diff = rel[-m:] - rel[-m - 1:-1]
    if norm == "abs":
        return float(np.abs(diff).sum())
    return float(np.linalg.norm(diff, axis=2).sum())


def paper_cost(fell: bool, fall_distance: float, marker_samples, *, c0: float = C0, intervals: int = STEADY_INTERVALS,
               norm: str = "abs", missing_interval_m: float = MISSING_INTERVAL_M) -> float:
    """Paper eq. 22: ``2 c0 - x_fall`` after a fall, else ``c0 + d_steady``.

    Args:
        fell: the model fell (MODEL_SPEC §2.8 stop conditions).
        fall_distance: x_fall, the forward distance travelled [m] (used only if ``fell``).
        marker_samples: (k, 7, 3) markers at the left heel strikes (see :func:`d_steady`).
        missing_interval_m: added per interval that :func:`d_steady` could not use because
            fewer than ``intervals + 1`` left heel strikes happened (walker's choice; the
            paper is silent). 0 reproduces a bare eq. 22-23.
    """
    if fell:
        # a fall never ranks with a gait: x_fall is capped below c0 (and a NaN distance counts as 0)
        x = float(fall_distance) if np.isfinite(fall_distance) else 0.0
        return float(2 * c0 - min(max(x, 0.0), 0.999 * c0))
    p = np.asarray(marker_samples, float).reshape(-1, len(MARKERS), 3)
    missing = max(int(intervals) - max(len(p) - 1, 0), 0)
    return float(c0 + d_steady(p, intervals, norm) + missing_interval_m * missing)


# ------------------------------------------------------------------ objective interface
@dataclass
class EvalResult:
    """One evaluation: ``cost`` (lower is better), whether and when [s] the model fell, and
    a JSON-able ``info`` dict written to ``evaluations.jsonl``."""

    cost: float
    fell: bool = False
    fall_time: float | None = None
    info: dict = dc_field(default_factory=dict)


class Objective:
    """Base class: a scenario schema, parameter groups, a cost configuration and ``evaluate``.

    Subclasses set:

    * ``name``, ``description``;
    * ``schema`` -- the scenario dataclass (a property where the import is heavy);
    * ``Config`` -- a typed dataclass of cost options (``--cost KEY=VALUE``) or None;
    * ``groups`` -- ``{group: (dotted field or prefix, ...)}``: names accepted by ``--params``
      besides the fields themselves (any nested dataclass field is a group too);
    * ``default_params`` -- what is tuned when ``--params`` is not given;
    * ``default_overrides`` -- ``key=value`` applied to the schema defaults when no scenario
      file is given;
    * ``default_bounds`` -- ``{field: (lo, hi)}`` narrower than the fields' ``range``;
    * ``default_sigma`` -- CMA's initial step in the normalised space [0, 1].

    ``fail_cost`` must exceed every cost a successful evaluation can return.
    """

    name = ""
    description = ""
    Config = None
    groups: dict = {}
    default_params: tuple = ()
    default_overrides: tuple = ()
    default_bounds: dict = {}
    default_sigma: float = 0.2

    def __init__(self, config=None):
        if config is None and self.Config is not None:
            config = self.Config()
        self.config = config

    @property
    def schema(self):
        raise NotImplementedError

    @property
    def fail_cost(self) -> float:
        return FAIL_COST

    def prepare(self) -> None:
        """Import what ``evaluate`` needs (called once per worker before its first task)."""

    def check(self, scenario) -> None:
        """Raise ``ValueError`` if this objective cannot evaluate ``scenario`` at all (checked
        once on the base scenario, before the run starts)."""

    def evaluate(self, scenario) -> EvalResult:
        raise NotImplementedError

    def evaluate_at(self, scenario, generation: int) -> EvalResult:
        """``evaluate`` for a candidate of ``generation`` (what the workers call): an objective whose
        cost has per-generation randomness (common random numbers) overrides this."""
        return self.evaluate(scenario)

    def __repr__(self):
        return f"{type(self).__name__}({self.config!r})"


# ------------------------------------------------------------------ reach (fixed trunk)
@dataclass
class ReachCost:
    metric: str = field("mean_joint_nrmse", choices=("mean_joint_nrmse", "max_joint_nrmse", "ankle_path_nrmse"),
                        doc="joint nRMSE over the whole trial (mean or max over the 4 joints), or the ankle-path "
                            "nRMSE averaged over the movements")


class ReachObjective(Objective):
    """nRMSE between the realised and the planned movement of a fixed-trunk reaching study.

    The base scenario defaults to a 1-s, 1-Hz sinusoid (two movements). Joint nRMSE is
    :func:`walker.studies.analysis.joint_nrmse` over the whole trial, the ankle path nRMSE
    :func:`walker.studies.analysis.path_nrmse` per movement (mean). A run that diverges counts as a
    fall at its divergence time: cost 2c₀ − t_diverged [s].
    """

    name = "reach"
    description = "nRMSE of a short fixed-trunk reaching study (cheap, real Drake simulation)"
    Config = ReachCost
    groups = {"estimator": ("state_estimate_tau_s",), "posture": ("trunk_height_m",)}
    default_params = ("state_estimate_tau_s",)
    default_overrides = ("study=sinusoid", "sinusoid.duration_s=1.0")

    @property
    def schema(self):
        from ..studies.reaching import ReachScenario  # lazy: the study (diagrams, compiled kernels) only where it runs

        return ReachScenario

    def prepare(self) -> None:
        from ..studies import reaching  # noqa: F401  # lazy: as in schema; imported once per worker

    def check(self, scenario) -> None:
        if scenario.study not in ("center-out", "sinusoid"):
            raise ValueError(f"the reach objective runs the center-out or sinusoid study, not {scenario.study!r} "
                             f"(--set study=sinusoid)")

    def evaluate(self, scenario) -> EvalResult:
        from ..studies import reaching as R  # lazy: as in schema

        if scenario.study == "center-out":
            mv = R.center_out_movements(scenario)
        elif scenario.study == "sinusoid":
            mv = R.sinusoid_movements(scenario)
        else:
            raise ValueError("the reach objective runs the center-out or sinusoid study, not random")
        res = R.simulate(scenario, mv)
        info = {"status": res["status"], "reason": res["reason"], "sim_s": res["sim_s"], "wall_s": res["wall_s"]}
        if res["status"] != "completed":
            return EvalResult(self.fail_cost - res["sim_s"], fell=True, fall_time=res["sim_s"], info=info)
        sl = R._leg_slice(scenario.leg)
        t, q_leg = res["t"], res["joint_state"][:, sl]
        planned = R.planned_trajectory(mv, t, scenario.leg)
        m = (t >= mv.settle - 1e-9) & (t <= mv.end_time + 1e-9)
        nrmse = analysis.joint_nrmse(q_leg[m], planned[m])
        info["joint_nrmse"] = [float(v) for v in nrmse]
        p_act, p_plan = ankle_positions(q_leg, scenario.leg), ankle_positions(planned, scenario.leg)
        path = [analysis.path_nrmse(p_act[w], p_plan[w]) for w in R.movement_windows(mv, t)]
        info["ankle_path_nrmse"] = float(np.mean(path))
        cost = {"mean_joint_nrmse": float(np.mean(nrmse)), "max_joint_nrmse": float(np.max(nrmse)),
                "ankle_path_nrmse": info["ankle_path_nrmse"]}[self.config.metric]
        return EvalResult(cost, info=info)


# ------------------------------------------------------------------ walking (the paper's)
@dataclass
class WalkingCost:
    """Cost options of the walking objective: paper eq. 22-23 plus optional weighted terms.

    The extra terms are added in the non-fall branch only, ``J = c0 + d_steady + Σ w_k T_k``,
    so that (as long as Σ w_k T_k < c0) every fall still costs more than every gait:

    * speed: ``(v - target_speed)²`` [m²/s²], v = ``speed_m_s`` or ``distance_m / duration_s``;
    * effort: mean over time and muscles of the squared activation (``effort``, ``activation``,
      else the stimulation);
    * tracking: RMSE [rad] of the mean left stride against the mean of the human reference
      ``human_reference`` (:mod:`walker.studies.human_reference`), over the joints that reference
      has: hip pitch, hip roll, knee and ankle for ``fukuchi2018``, hip pitch, knee and ankle for
      ``myoassist`` (the clinical angles are the Geyer angles with a sign flip and an offset, so
      the RMSE is the same in either convention);
    * end speed: ``(v_end − target_speed)²`` with v_end the trunk-COM speed over the last left
      stride (markers at the last two left heel strikes): a gait that slowly runs down is
      penalised although it is still up at the end of the evaluation;
    * gait: ``z_cadence² + z_stance²``, the squared distances of the steady-state cadence and
      stance fraction from the human means in human SDs (``HUMAN`` of
      ``walker.studies.walking``: 114.7 ± 5.6 steps/min, 0.603 ± 0.011); a gait too short to
      measure counts as :data:`GAIT_MISSING_Z` SDs off in both;
    * pushes (``push_trials`` > 0, :func:`push_term`): after the walk, ``push_trials`` trunk pushes
      of ``push_pulse_s`` from clones of the walk's context (:func:`run_push_trials`: the walk of
      the base cost is the walk-up), each at a random onset phase (one of ``push_onsets``
      consecutive heel strikes after the walk's ``duration_s``, plus a delay uniform in
      [0, ``push_delay_max_s``]), a random direction
      (``push_directions``) and a random force (:func:`push_draws`); the term is
      ``push_weight · (n_fell / n + push_shortfall_weight · mean_i (1 − t_up,i / T))`` with
      T = ``push_pulse_s + push_survive_s`` and t_up,i the time trial i stayed up after its pulse
      began (T if it survived): the fall fraction ranks candidates, the shortfall gives CMA-ES a
      slope between "falls at once" and "falls late". The draws depend on ``push_seed`` and the
      generation only (common random numbers: every candidate of a generation meets the same
      pushes; the next generation meets new ones). Keep ``push_weight · (1 +
      push_shortfall_weight) < c0`` so that every unperturbed fall still costs more than any gait.
      A walk that falls before the pushes skips them (its cost is the fall's);
    * solver variants (``contact_solvers``): the whole cost (walk and pushes) with each contact
      solver, averaged like the starts (every start × every solver).
    """

    c0: float = field(C0, range=(1.0, 1e6), doc="paper eq. 22 normalisation constant")
    steady_intervals: int = field(STEADY_INTERVALS, range=(1, 100), doc="left heel-strike intervals in d_steady (paper: 3)")
    marker_norm: str = field("abs", choices=("abs", "euclidean"), doc="Σ|Δ| per coordinate (as built) or per-marker distance")
    missing_interval_m: float = field(MISSING_INTERVAL_M, range=(0.0, 1e4),
                                      doc="penalty per heel-strike interval missing from d_steady [m] (0 = bare paper)")
    speed_weight: float = field(0.0, range=(0.0, 1e6), doc="weight of (v - target_speed)² [s²/m²]")
    target_speed_m_s: float = field(1.24, range=(0.0, 5.0), doc="1.24 m/s: Fukuchi et al. 2018, comfortable speed")
    effort_weight: float = field(0.0, range=(0.0, 1e6), doc="weight of the mean squared activation")
    tracking_weight: float = field(0.0, range=(0.0, 1e6), doc="weight of the stride RMSE against the human reference [1/rad]")
    human_reference: str = field(DEFAULT_REFERENCE, choices=REFERENCES,
                                 doc="human curves of the tracking term (walker.studies.human_reference)")
    gait_weight: float = field(0.0, range=(0.0, 1e6), doc="weight of z_cadence² + z_stance² against the human means and SDs")
    end_speed_weight: float = field(0.0, range=(0.0, 1e6),
                                    doc="weight of (v_end - target_speed)² [s²/m²], v_end over the last left stride")
    steady_after_s: float = field(4.0, range=(0.0, 3600.0), doc="the gait term measures cadence and stance after this time")
    start_speeds_m_s: list[float] = field([], range=(0.0, 2.5),
                                          doc="walk each candidate from each of these initial speeds (initial_speed_m_s) "
                                              "and average the costs; empty = the scenario's own start")
    contact_solvers: list[str] = field([], choices=CONTACT_SOLVERS,
                                       doc="evaluate each candidate with each of these contact solvers (contact_solver) "
                                           "and average the costs (with every start); empty = the scenario's own solver")
    push_trials: int = field(0, range=(0, 100), doc="push trials per walk (0 = no push term)")
    push_weight: float = field(100.0, range=(0.0, 1e5), doc="weight of (fall fraction + shortfall term) of the pushes")
    push_shortfall_weight: float = field(1.0, range=(0.0, 100.0),
                                         doc="weight of the mean survival-time shortfall 1 - t_up/T inside the push term")
    push_directions: list[str] = field(list(PUSH_DIRECTIONS), choices=PUSH_DIRECTIONS + ("angle",),
                                       doc="the trials cycle through these (order shuffled per generation); 'angle' = a "
                                           "uniform random horizontal angle (force band from the paper's forces by "
                                           "push_force_of_angle)")
    push_force_fraction: list[float] = field([0.5, 1.0], range=(0.0, 5.0),
                                             doc="[lo, hi]: force uniform in lo..hi times the paper's force of the direction "
                                                 "(340 lateral, 305 medial, 165 forward, 130 backward N)")
    push_force_N: list[float] = field([], range=(0.0, 5000.0),
                                      doc="[lo, hi] [N]: force uniform in this band whatever the direction (replaces "
                                          "push_force_fraction when given)")
    push_pulse_s: float = field(0.2, range=(0.01, 2.0), doc="pulse duration (paper 0.2 s)")
    push_survive_s: float = field(3.0, range=(0.2, 60.0), doc="a trial survives when the model is up this long after the pulse")
    push_onsets: int = field(2, range=(1, 20), doc="consecutive heel strikes (alternating legs) the onsets are drawn from")
    push_delay_max_s: float = field(0.5, range=(0.0, 5.0),
                                    doc="the pulse starts a uniform random delay in [0, this] after the onset heel strike "
                                        "(0.5 s: about one step, so every phase of the step is pushed)")
    push_seed: int = field(0, range=(0, 2**31 - 1), doc="seed of the push draws (with the generation number)")

    def check(self):
        for name in ("push_force_fraction", "push_force_N"):
            band = getattr(self, name)
            if band and (len(band) != 2 or band[0] > band[1]):
                raise ScenarioError(f"{name} = {band}: give [lo, hi] with lo <= hi")
        if not self.push_force_N and not self.push_force_fraction and self.push_trials:
            raise ScenarioError("push_force_fraction or push_force_N: give a force band for the push trials")
        if self.push_trials and self.push_weight * (1.0 + self.push_shortfall_weight) >= self.c0:
            raise ScenarioError(f"push_weight = {self.push_weight} with push_shortfall_weight = {self.push_shortfall_weight}: "
                                f"push_weight * (1 + push_shortfall_weight) must stay below c0 = {self.c0} (a pushed fall "
                                f"must not cost more than an unperturbed one)")
        if not self.push_directions:
            raise ScenarioError("push_directions: give at least one of " + ", ".join(PUSH_DIRECTIONS + ("angle",)))


#: z-score given to a cadence or stance fraction that could not be measured (too few steps)
GAIT_MISSING_Z = 10.0


# ------------------------------------------------------------------ push trials (robustness)
def push_force_of_angle(angle_deg: float, paper=PAPER_PUSH_N) -> float:
    """The paper's threshold [N] interpolated to a horizontal angle (0° forward, 90° lateral,
    180° backward, 270° medial; :func:`walker.body.perturbation.push_direction_angle`): the ellipse
    through the two named thresholds of the angle's quadrant,

    .. math::  F(\\alpha) = \\left[(\\cos\\alpha / F_{fb})^2 + (\\sin\\alpha / F_{lm})^2\\right]^{-1/2}

    (F_fb forward if cos α ≥ 0 else backward, F_lm lateral if sin α ≥ 0 else medial)."""
    a = math.radians(float(angle_deg))
    c, s = math.cos(a), math.sin(a)
    ffb = paper["forward"] if c >= 0 else paper["backward"]
    flm = paper["lateral"] if s >= 0 else paper["medial"]
    return float(1.0 / math.sqrt((c / ffb) ** 2 + (s / flm) ** 2))


def push_draws(config: WalkingCost, generation: int) -> list[dict]:
    """The ``push_trials`` pushes of one generation: ``[{onset, delay_s, direction, angle_deg, force_N}]``.

    Drawn from ``numpy.random.default_rng(SeedSequence([push_seed, generation]))``, so every candidate
    of a generation (any worker, any machine) meets the same pushes and the next generation new ones.
    ``direction`` is a name of the four directions or ``None`` for an angle draw. Named directions
    cycle through ``push_directions`` in an order shuffled per generation (stratified: with 4 or
    more trials every listed direction is pushed).
    """
    c = config
    rng = np.random.default_rng(np.random.SeedSequence([int(c.push_seed), int(generation)]))
    order = list(rng.permutation(len(c.push_directions)))
    out = []
    for i in range(int(c.push_trials)):
        name = c.push_directions[order[i % len(order)]]
        onset = int(rng.integers(c.push_onsets))
        delay = float(rng.uniform(0.0, c.push_delay_max_s))
        angle = float(rng.uniform(0.0, 360.0))
        u = float(rng.uniform(0.0, 1.0))
        if name == "angle":
            direction, paper_f = None, push_force_of_angle(angle)
        else:
            direction, angle, paper_f = name, DIRECTION_ANGLE_DEG[name], PAPER_PUSH_N[name]
        lo, hi = (c.push_force_N if c.push_force_N else [f * paper_f for f in c.push_force_fraction])
        out.append({"onset": onset, "delay_s": delay, "direction": direction, "angle_deg": angle,
                    "force_N": float(lo + u * (hi - lo))})
    return out


def push_term(config: WalkingCost, trials: list[dict]) -> tuple[float, dict]:
    """The push term of :class:`WalkingCost` from trial outcomes ``[{survived, up_s}]`` (``up_s``:
    time up after the pulse began, capped at T = pulse + survive): ``(term, info)``."""
    c = config
    T = c.push_pulse_s + c.push_survive_s
    n = len(trials)
    if n == 0:
        return 0.0, {"push_fell_fraction": 0.0, "push_shortfall": 0.0}
    fell = sum(1 for t in trials if not t["survived"])
    short = float(np.mean([0.0 if t["survived"] else 1.0 - min(max(float(t["up_s"]), 0.0), T) / T for t in trials]))
    term = c.push_weight * (fell / n + c.push_shortfall_weight * short)
    return float(term), {"push_fell_fraction": fell / n, "push_shortfall": short, "push_term": float(term)}


def run_push_trials(scenario, config: WalkingCost, draws: list[dict]) -> tuple:
    """The walk of ``scenario`` and the draws as real push trials after it: ``(WalkResult, trials)``.

    One simulator (:class:`walker.studies.push.PushTrials`) walks ``scenario.duration_s`` (the walk
    the base cost is computed from, :meth:`PushTrials.walk`), walks on to the ``push_onsets``
    heel strikes after it (the first a left one) and runs every trial from a clone of its onset's
    context: ``trials = [{survived, up_s, ...draw}]``. If the walk falls the list is empty; a walk
    that falls between the onsets counts every trial at a later onset as fallen at once (up_s = 0).
    """
    from ..studies.push import PushScenario, PushTrials  # lazy: Drake

    c = config
    pscn = PushScenario(walk=scenario, walk_in_s=scenario.duration_s, onsets=c.push_onsets, onset_spacing_steps=1,
                        first_leg="left", pulse_s=c.push_pulse_s, survive_s=c.push_survive_s)
    pt = PushTrials(pscn)
    walk = pt.walk()
    if walk.fell:
        return walk, []
    out = []
    for d in draws:
        try:
            r = pt.trial(d["onset"], d["direction"] if d["direction"] is not None else d["angle_deg"], d["force_N"],
                         trace=False, delay_s=d["delay_s"])
        except RuntimeError as e:  # the walk-up fell: no gait to push
            out.append({**d, "survived": False, "up_s": 0.0, "error": str(e).splitlines()[0]})
            continue
        up = None if r["survived"] else max(r["fall_after_onset_s"] - d["delay_s"], 0.0)
        out.append({**d, "survived": bool(r["survived"]), "up_s": c.push_pulse_s + c.push_survive_s if up is None else up,
                    "onset_leg": r["onset_leg"], "fall_reason": r["fall_reason"]})
    return walk, out

def walking_groups() -> dict:
    """Groups of the walking objective: :data:`walker.model.params.PARAM_GROUPS` as dotted paths of
    ``WalkScenario`` (``{"basis": ("params.S0_HFL", ...), ...}``)."""
    return {g: tuple(f"params.{n}" for n in names) for g, names in PARAM_GROUPS.items()}


class WalkingObjective(Objective):
    """The paper's tuning cost on a walking simulation (eq. 22-23).

    Contract with ``walker.studies.walking`` (imported when first needed):

    * ``WalkScenario`` -- a typed scenario dataclass (:mod:`walker.model.scenario` ``field``\\ s with
      ``range``) that round-trips through ``dump_scenario``/``load_scenario`` (candidates travel
      to the workers as YAML text); the groups ``--params`` accepts come from
      :func:`walking_groups` (:data:`walker.model.params.PARAM_GROUPS`: basis, stance_reflexes, …);
    * ``simulate_walk(scenario) -> WalkResult`` (:class:`walker.studies.walking.WalkResult`): the
      cost reads ``fell``, ``fall_time_s``, ``distance_m`` (x_fall if fallen) and
      ``markers_at_left_heel_strikes`` ((k, 7, 3): [Ball_R, ankle_R, hip_R, trunk COM, hip_L,
      Ball_L, ankle_L] [m] at every left heel strike); and, only when the corresponding weight is
      non-zero, ``duration_s`` (speed term), ``stimulation`` (effort term), ``t``,
      ``joint_angles`` and ``left_heel_strike_times_s`` (tracking and end-speed terms), and what
      :func:`walker.studies.gait_analysis.analyse_gait` reads (gait term).
    """

    name = "walking"
    description = "paper eq. 22-23 on a walking simulation (walker.studies.walking)"
    Config = WalkingCost
    #: the start is the authors' optimum; a gain's range is (0, 10 x nominal), so 0.05 of the
    #: range is about half the nominal value
    default_sigma = 0.05

    @property
    def schema(self):
        return _walking_module().WalkScenario

    @property
    def groups(self):
        return walking_groups()

    @property
    def default_params(self):
        return tuple(self.groups)

    @property
    def fail_cost(self) -> float:
        return 2 * self.config.c0

    def prepare(self) -> None:
        _walking_module()

    def evaluate(self, scenario, generation: int = 0) -> EvalResult:
        """The cost of ``scenario``: every start × every contact solver (the scenario's own when the
        lists are empty), each walked and, with ``push_trials``, pushed with the draws of
        ``generation`` (:func:`push_draws`); several variants are averaged (:func:`combine_variants`)."""
        c = self.config
        draws = push_draws(c, generation) if c.push_trials else []
        starts, solvers = list(c.start_speeds_m_s), list(c.contact_solvers)
        if not starts and not solvers:
            return self.evaluate_one(scenario, draws)
        keys = [{**({"initial_speed_m_s": float(v)} if v is not None else {}), **({"contact_solver": m} if m else {})}
                for v in (starts or [None]) for m in (solvers or [None])]
        results = [self.evaluate_one(dataclasses.replace(scenario, **k), draws) for k in keys]
        return combine_variants(keys, results)

    def evaluate_at(self, scenario, generation: int) -> EvalResult:
        return self.evaluate(scenario, generation)

    def evaluate_one(self, scenario, draws=()) -> EvalResult:
        """One walk of ``scenario`` (:meth:`cost_of`) and, unless it fell, the push trials ``draws``
        (:func:`run_push_trials`, :func:`push_term`) added to its cost."""
        if not draws:
            return self.cost_of(_walking_module().simulate_walk(scenario))
        walk, trials = run_push_trials(scenario, self.config, list(draws))
        r = self.cost_of(walk)
        if r.fell:
            r.info["push_skipped"] = "the walk fell before the pushes"
            return r
        term, info = push_term(self.config, trials)
        r.info.update(info)
        r.info["push_trials"] = [[t["direction"] or round(t["angle_deg"], 1), round(t["force_N"], 1), round(t["delay_s"], 3),
                                  bool(t["survived"]), round(float(t["up_s"]), 3)] for t in trials]
        return EvalResult(r.cost + term, fell=r.fell, fall_time=r.fall_time, info=r.info)

    def cost_of(self, res) -> EvalResult:
        """Eq. 22-23 (plus the weighted terms) of a :class:`walker.studies.walking.WalkResult`."""
        c = self.config
        fell = bool(res.fell)
        markers = np.asarray(_need(res, "markers_at_left_heel_strikes", "paper"), float).reshape(-1, len(MARKERS), 3)
        dist = float(res.distance_m)
        info = {"distance_m": dist, "left_heel_strikes": int(len(markers))}
        fall_time = None if res.fall_time_s is None or not fell else float(res.fall_time_s)
        cost = paper_cost(fell, dist, markers, c0=c.c0, intervals=c.steady_intervals, norm=c.marker_norm,
                          missing_interval_m=c.missing_interval_m)
        if not fell:
            info["d_steady_m"] = d_steady(markers, c.steady_intervals, c.marker_norm)
            if c.speed_weight:
                v = dist / float(_need(res, "duration_s", "speed"))
                info["speed_m_s"] = float(v)
                info["speed_term"] = c.speed_weight * (float(v) - c.target_speed_m_s) ** 2
                cost += info["speed_term"]
            if c.effort_weight:
                e = float(np.mean(np.square(np.asarray(_need(res, "stimulation", "effort"), float))))
                info["effort"] = e
                info["effort_term"] = c.effort_weight * e
                cost += info["effort_term"]
            if c.tracking_weight:
                t = np.asarray(_need(res, "t", "tracking"), float)
                _need(res, "plant_state", "tracking")
                ref = human_reference(c.human_reference)
                q = res.joint_angles[:, ref.q_columns()]
                hs = np.asarray(_need(res, "left_heel_strike_times_s", "tracking"), float)
                stride = mean_stride(t, q, hs, c.steady_intervals)
                rmse = float(np.sqrt(np.mean((stride - ref.geyer_stride()) ** 2))) if len(stride) else math.pi
                info["tracking_rmse_rad"] = rmse
                info["tracking_term"] = c.tracking_weight * rmse
                cost += info["tracking_term"]
            if c.end_speed_weight:
                ts = np.asarray(_need(res, "left_heel_strike_times_s", "end speed"), float)
                if len(markers) >= 2 and len(ts) >= 2:
                    d = markers[-1, 3] - markers[-2, 3]  # trunk COM, model axes (x forward, z right)
                    v_end = float(np.hypot(d[0], d[2]) / max(ts[-1] - ts[-2], 1e-9))
                else:
                    v_end = 0.0
                info["end_speed_m_s"] = v_end
                info["end_speed_term"] = c.end_speed_weight * (v_end - c.target_speed_m_s) ** 2
                cost += info["end_speed_term"]
            if c.gait_weight:
                W = _walking_module()
                dur = float(_need(res, "duration_s", "gait"))
                gait = W.analyse_gait(res, min(c.steady_after_s, 0.5 * dur))
                z = []
                for key in ("cadence_steps_per_min", "stance_fraction"):
                    v = gait.get(key)
                    mean, sd = W.HUMAN[key]
                    z.append(GAIT_MISSING_Z if v is None else (float(v) - mean) / sd)
                    info[key] = None if v is None else float(v)
                info["gait_z"] = z
                info["gait_term"] = c.gait_weight * float(z[0] ** 2 + z[1] ** 2)
                cost += info["gait_term"]
        return EvalResult(float(cost), fell=fell, fall_time=fall_time, info=info)


def combine_starts(starts, results) -> EvalResult:
    """One candidate walked from several starts: :func:`combine_variants` keyed by initial speed."""
    return combine_variants([{"initial_speed_m_s": float(v)} for v in starts], results)


def combine_variants(keys, results) -> EvalResult:
    """One candidate evaluated in several variants (starts, contact solvers; ``keys``: the scenario
    fields of each): the mean cost; it "fell" if any walk fell (``fall_time``: the earliest fall);
    ``info["starts"]`` keeps every variant's key and info."""
    fell = [r for r in results if r.fell]
    info = {"starts": [{**k, "cost": r.cost, "fell": r.fell, "fall_time": r.fall_time, **r.info}
                       for k, r in zip(keys, results)]}
    return EvalResult(float(np.mean([r.cost for r in results])), fell=bool(fell),
                      fall_time=min(r.fall_time for r in fell) if fell else None, info=info)


def _need(res, field: str, term: str):
    value = getattr(res, field)
    if value is None:
        raise KeyError(f"the {term} term needs the walk result's {field!r}")
    return value


def _walking_module():
    try:
        from ..studies import walking  # lazy: the walking study (diagrams, compiled kernels) only where it runs
    except ImportError as e:
        raise ImportError(f"the walking objective needs walker.studies.walking (WalkScenario, simulate_walk): {e}") from e
    return walking


#: name -> Objective class
OBJECTIVES = {cls.name: cls for cls in (WalkingObjective, ReachObjective)}


def objective_class(spec: str) -> type:
    """The :class:`Objective` subclass named by ``spec``: a name in :data:`OBJECTIVES` or an
    import path ``package.module:Class`` (importable in every worker process too: local
    workers are spawned with this process's ``sys.path``, Dask workers need it installed).

    Raises ``KeyError`` (unknown name), ``ImportError`` (module or class not found) or
    ``TypeError`` (not an Objective subclass), each naming ``spec``.
    """
    if spec in OBJECTIVES:
        return OBJECTIVES[spec]
    module, sep, qualname = str(spec).partition(":")
    if not sep or not module or not qualname:
        raise KeyError(f"unknown objective {spec!r}: choose one of {', '.join(OBJECTIVES)} or give an import path "
                       f"package.module:Class")
    try:
        obj = importlib.import_module(module)
    except ImportError as e:
        raise ImportError(f"objective {spec!r}: cannot import module {module!r}: {e}") from e
    try:
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ImportError(f"objective {spec!r}: module {module!r} has no {qualname!r}") from None
    if not (isinstance(obj, type) and issubclass(obj, Objective)):
        raise TypeError(f"objective {spec!r} is not a subclass of walker.tuning.objectives.Objective")
    return obj


def objective_spec(objective: Objective) -> str:
    """What names ``objective``'s class for :func:`objective_class` (stored in ``run.json``, so
    that ``--resume`` finds it again): its registered name, else its import path."""
    cls = type(objective)
    if OBJECTIVES.get(cls.name) is cls:
        return cls.name
    return f"{cls.__module__}:{cls.__qualname__}"


def get_objective(name: str, config=None) -> Objective:
    """An instance of :func:`objective_class` ``(name)`` with cost options ``config``."""
    return objective_class(name)(config)


__all__ = ["C0", "FAIL_COST", "MARKERS", "d_steady", "paper_cost", "mean_stride", "EvalResult",
           "Objective", "ReachObjective", "ReachCost", "WalkingObjective", "WalkingCost", "OBJECTIVES", "get_objective",
           "objective_class", "objective_spec", "push_draws", "push_term", "push_force_of_angle", "run_push_trials",
           "combine_variants", "combine_starts"]
