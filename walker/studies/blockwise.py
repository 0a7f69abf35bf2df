r"""Single blocks driven alone from their ports (the block-wise analysis notebook).

Every block of the walking diagram is a discrete Drake system with one periodic update (or
stateless). :class:`BlockDriver` puts one block in its own context, fixes its input ports to
values the caller chooses and advances it by its own update, so a block can be studied without
the rest of the model — the way one would probe a Simulink subsystem with signal sources:

* :func:`muscle_surface`: a muscle's force over fibre length and velocity at full activation
  (Hill law of MODEL_SPEC §3.3: :math:`F = F_{max}\,(f_v (A f_l + f_{pe}) - f_{be})`);
* :func:`muscle_step_response`: a muscle held isometric, its stimulation stepped;
* :func:`stretch_reflex_ramp`: the swing stretch reflex (§5) under a ramp stretch, for several
  descending commands;
* :func:`planner_replan`: the minimum-jerk planner (§6.4) driving an ideal joint
  (:math:`\ddot q = \ddot q_{des}`) that is kicked mid-movement: it re-plans and still arrives;
* :func:`record_walk` and :func:`replay_stance`: a walk's recorded stance-reflex inputs replayed
  through one leg's :class:`walker.spinal.stance_reflexes.DelayedStanceReflexes` alone; its
  output equals the in-loop one, and its seven modules' contributions (§4.2) are read off.

The authors' recorded fixed-trunk signals replayed through our blocks are
:mod:`walker.studies.authors_replay`.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, System

from ..diagrams import build_walker
from ..model.params import JOINT_NAMES, MUSCLE_NAMES, N_JOINTS, N_MUSCLES, initial_joint_angles, muscle_constants
from ..muscles.mtu import MuscleBank, mtu_lengths
from ..spinal.stance_reflexes import DelayedStanceReflexes
from ..spinal.stretch_reflex import StretchReflex
from ..supraspinal.planner import MinimumJerkPlanner
from .gait_analysis import heel_strike_indices
from .walking import build_options, initial_options, walk_scenario


class BlockDriver:
    """One discrete block alone: its own context, inputs fixed by the caller, stepped by its update.

    ``set(port=value, ...)`` fixes input ports, ``output(port)`` evaluates an output port at the
    current state and inputs, ``step()`` applies the block's unique periodic discrete update at
    the current time (the state at ``t + h`` from the state and inputs at ``t``) and advances the
    time by the period ``h``. So a loop ``set → output → step`` samples the block as the diagram
    does: outputs at ``t_k`` from the state at ``t_k``, the update from the inputs held at ``t_k``.
    """

    def __init__(self, system: System, period: float):
        self.system, self.period = system, float(period)
        self.context = system.CreateDefaultContext()
        self.k = 0

    @property
    def time(self) -> float:
        return self.k * self.period

    def set(self, **inputs) -> None:
        for name, value in inputs.items():
            self.system.GetInputPort(name).FixValue(self.context, np.asarray(value, float))

    def output(self, name: str) -> np.ndarray:
        return np.array(self.system.GetOutputPort(name).Eval(self.context), float)

    def step(self) -> None:
        values = self.system.EvalUniquePeriodicDiscreteUpdate(self.context)
        self.context.SetDiscreteState(values)
        self.k += 1
        self.context.SetTime(self.k * self.period)


# ------------------------------------------------------------------------------ muscle
@dataclass
class MuscleSurface:
    """:func:`muscle_surface`: arrays (n_length, n_load) over the grid of fibre length × load."""

    muscle: str
    fiber_length_rel: np.ndarray    # l_ce / l_opt [-]
    fiber_velocity_rel: np.ndarray  # v_ce / v_max [-], negative = shortening
    force_rel: np.ndarray           # F / F_max [-]
    force_length: np.ndarray        # f_l [-]
    force_velocity: np.ndarray      # f_v [-]
    activation: float


def muscle_surface(muscle: str = "left_SOL", *, fiber_length_rel=np.linspace(0.45, 1.35, 37),
                   load=np.linspace(0.0, 1.45, 30), activation: float = 1.0) -> MuscleSurface:
    r"""Force–length–velocity surface of one muscle of :class:`walker.muscles.mtu.MuscleBank`, read off
    its output ports: for every fibre length :math:`\tilde l = l_{ce}/l_{opt}` and every ``load``
    :math:`r` the state is set to :math:`(A, l_{ce})` and the MTU length to
    :math:`l_{ce} + l_{slack}(1 + \varepsilon_{ref}\sqrt{r A f_l(\tilde l)})`, so that the tendon carries
    :math:`F_{se} = r A f_l F_{max}`; the block then gives the fibre velocity at which the fibre
    carries that force (:math:`f_v \approx r` inside the plain range). ``load`` from 0 (maximal
    shortening velocity) through 1 (isometric) to the eccentric plateau N = 1.5."""
    mc = muscle_constants()
    i = _index(MUSCLE_NAMES, muscle, "muscle")
    bank = MuscleBank()
    ctx = bank.CreateDefaultContext()
    lt = np.asarray(fiber_length_rel, float)
    r = np.asarray(load, float)
    shape = (len(lt), len(r))
    out = {k: np.empty(shape) for k in ("v", "F", "fl", "fv")}
    for a, l_rel in enumerate(lt):
        l_ce = l_rel * mc.l_opt
        f_l = np.exp(np.log(mc.c) * np.abs((l_rel - 1.0) / mc.w) ** 3)
        for b, load_b in enumerate(r):
            l_mtu = l_ce + mc.l_slack * (1.0 + mc.eps_ref * np.sqrt(load_b * activation * f_l))
            ctx.SetDiscreteState(np.concatenate([np.full(N_MUSCLES, activation), l_ce]))
            bank.GetInputPort("mtu_length").FixValue(ctx, l_mtu)
            out["F"][a, b] = bank.GetOutputPort("force").Eval(ctx)[i] / mc.F_max[i]
            out["v"][a, b] = bank.GetOutputPort("fiber_velocity").Eval(ctx)[i] / mc.v_max[i]
            out["fl"][a, b] = bank.GetOutputPort("force_length").Eval(ctx)[i]
            out["fv"][a, b] = bank.GetOutputPort("force_velocity").Eval(ctx)[i]
    return MuscleSurface(muscle, np.repeat(lt[:, None], len(r), axis=1), out["v"], out["F"], out["fl"], out["fv"], activation)


@dataclass
class StepResponse:
    """:func:`muscle_step_response`: per sample (n,)."""

    muscle: str
    t: np.ndarray
    stimulation: np.ndarray
    activation: np.ndarray
    force: np.ndarray         # [N]
    fiber_length: np.ndarray  # [m]


def muscle_step_response(muscle: str = "left_SOL", *, before: float = 0.01, after: float = 1.0, t_step: float = 0.05,
                         t_end: float = 0.3, q=None, period: float = 1e-3) -> StepResponse:
    r"""A muscle held isometric (MTU length fixed at the posture ``q``, default the walking q(0);
    :math:`\dot l_{mtu} = 0`), its stimulation stepped from ``before`` to ``after`` at ``t_step``.
    It starts with A = 0.01 and a just-slack tendon (:meth:`MuscleBank.set_initial_state`).
    The activation is :math:`A(t) = S + (A_0 - S)e^{-(t - t_0)/\tau_A}` (τ_A = 10 ms); the force
    rises as the fibre shortens against the tendon."""
    i = _index(MUSCLE_NAMES, muscle, "muscle")
    l_mtu = mtu_lengths(initial_joint_angles() if q is None else np.asarray(q, float))
    drv = BlockDriver(MuscleBank(period=period), period)
    drv.system.set_initial_state(drv.context, l_mtu)
    drv.set(mtu_length=l_mtu, mtu_velocity=np.zeros(N_MUSCLES))
    n = int(round(t_end / period)) + 1
    rows = np.empty((n, 4))
    for k in range(n):
        S = before if drv.time < t_step - 1e-12 else after
        drv.set(stimulation=np.full(N_MUSCLES, S))
        rows[k] = (S, drv.output("activation")[i], drv.output("force")[i], drv.output("fiber_length")[i])
        drv.step()
    return StepResponse(muscle, np.arange(n) * period, *rows.T)


# ------------------------------------------------------------------------------ stretch reflex
@dataclass
class ReflexRamp:
    """:func:`stretch_reflex_ramp`: ``stimulation`` (n_commands, n) for each descending command."""

    muscle: str
    t: np.ndarray
    commands: np.ndarray      # u [m]
    fiber_length: np.ndarray  # (n,) l_ce [m]
    fiber_velocity: np.ndarray
    stimulation: np.ndarray


def stretch_reflex_ramp(muscle: str = "left_VAS", *, commands: Sequence[float] = (0.02, 0.05, 0.08, 0.11),
                        stretch_m: float = 0.02, ramp_s: tuple[float, float] = (0.05, 0.25), t_end: float = 0.35,
                        period: float = 1e-3) -> ReflexRamp:
    r"""The stretch reflex (:class:`walker.spinal.stretch_reflex.StretchReflex`, §5) of one muscle driven
    alone: the fibre held at l_opt, stretched by ``stretch_m`` at constant speed over ``ramp_s``, then held;
    the descending command u constant, each of ``commands``; filters settled at t = 0.

    .. math:: S = \mathrm{clip}(K_l(\hat u + \hat l_{ce}) + K_v(\hat{\dot u} + \hat v_{ce}) - h,\ 0.001,\ 1)

    so during the ramp S rises with slope :math:`K_l v` above :math:`K_l(u + l) - h`, plus the
    velocity term :math:`K_v v`; a larger command shifts the whole response up (descending
    modulation of the reflex threshold)."""
    i = _index(MUSCLE_NAMES, muscle, "muscle")
    l0 = muscle_constants().l_opt
    n = int(round(t_end / period)) + 1
    t = np.arange(n) * period
    t0, t1 = ramp_s
    v = stretch_m / (t1 - t0)
    inside = (t >= t0 - 1e-12) & (t < t1 - 1e-12)
    l_i = l0[i] + np.clip((t - t0) * v, 0.0, stretch_m)
    v_i = np.where(inside, v, 0.0)
    S = np.empty((len(commands), n))
    for c, u in enumerate(commands):
        reflex = StretchReflex(period=period)
        drv = BlockDriver(reflex, period)
        u22 = np.full(N_MUSCLES, float(u))
        reflex.set_initial_state(drv.context, u22, l0, np.zeros(N_MUSCLES), u22)
        drv.set(descending_command=u22)
        for k in range(n):
            l_ce, v_ce = l0.copy(), np.zeros(N_MUSCLES)
            l_ce[i], v_ce[i] = l_i[k], v_i[k]
            drv.set(fiber_length=l_ce, fiber_velocity=v_ce)
            S[c, k] = drv.output("stimulation")[i]
            drv.step()
    return ReflexRamp(muscle, t, np.asarray(commands, float), l_i, v_i, S)


# ------------------------------------------------------------------------------ planner
@dataclass
class PlannerRun:
    """:func:`planner_replan`: the planned joint's trajectory (n,) with and without the kick."""

    joint: str
    t: np.ndarray
    target: float
    duration: float
    kick_time: float
    kick: float
    q: np.ndarray            # kicked, re-planned
    q_undisturbed: np.ndarray
    q_not_replanned: np.ndarray  # the undisturbed plan plus the kick's drift (what a fixed plan would give)
    desired_acceleration: np.ndarray


def planner_replan(joint: str = "left_hip_pitch", *, movement: float = 0.4, duration: float = 0.5, kick_time: float = 0.2,
                   kick: float = 1.0, t_end: float | None = None, period: float = 1e-3) -> PlannerRun:
    r"""The minimum-jerk planner (:class:`walker.supraspinal.planner.MinimumJerkPlanner`, §6.4) alone,
    driving an ideal joint :math:`\ddot q = \ddot q_{des}` (semi-implicit Euler at ``period``) from
    the walking q(0) to q(0) + ``movement`` [rad] in ``duration`` [s]; at ``kick_time`` the joint's
    velocity jumps by ``kick`` [rad/s] (a perturbation). The planner re-plans from the measured
    state every period and still arrives at the target at ``duration``; a fixed plan would end off
    by ``kick·(duration − kick_time)`` (``q_not_replanned``)."""
    j = _index(JOINT_NAMES, joint, "joint")
    q0 = initial_joint_angles()
    target = q0.copy()
    target[j] += movement
    t_stop = duration + 0.1 if t_end is None else t_end
    n = int(round(t_stop / period)) + 1
    mask = np.zeros(N_JOINTS)
    mask[j] = 1.0

    def run(with_kick: bool):
        drv = BlockDriver(MinimumJerkPlanner(period=period), period)
        q, qd, qdd = q0.copy(), np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        drv.set(target=np.concatenate([target, np.zeros(2 * N_JOINTS)]), phase=[1.0, duration], swing_mask=mask)
        qs, acc = np.empty(n), np.empty(n)
        for k in range(n):
            if with_kick and abs(drv.time - kick_time) < 0.5 * period:
                qd[j] += kick
            drv.set(joint_state=np.concatenate([q, qd]), joint_acceleration=qdd)
            qs[k] = q[j]
            qdd = drv.output("desired_acceleration")
            acc[k] = qdd[j]
            drv.step()
            qd = qd + period * qdd
            q = q + period * qd
        return qs, acc

    q_kick, acc = run(True)
    q_free, _ = run(False)
    t = np.arange(n) * period
    drift = kick * np.clip(np.minimum(t, duration) - kick_time, 0.0, None)
    return PlannerRun(joint, t, float(target[j]), duration, kick_time, kick, q_kick, q_free, q_free + drift, acc)


# ------------------------------------------------------------------------------ stance modules
#: what :func:`record_walk` logs besides the walk's own loggers (the stance blocks' inputs and outputs)
STANCE_LOGS = ("muscles.force", "muscles.fiber_length", "stretch_reflex.stimulation", "stance_reflexes_left.stimulation",
               "stance_reflexes_right.stimulation")


@dataclass
class RecordedWalk:
    """:func:`record_walk`: the block-diagram walk's logs (name → (n, size)), sampled every period."""

    t: np.ndarray
    logs: dict
    period: float
    params: np.ndarray
    left_heel_strikes_s: np.ndarray


def record_walk(duration_s: float = 2.0, params: str = "drake", log: Sequence[str] = STANCE_LOGS) -> RecordedWalk:
    """``duration_s`` of the default walk (parameter set ``params``), block diagram, with the block
    outputs ``log`` recorded by name (:func:`walker.diagrams.build_walker`), every period."""
    scn = walk_scenario(params, duration_s=duration_s, controller="block_diagram")
    opts = build_options(scn)
    opts["log_period"] = scn.period_s
    builder = DiagramBuilder()
    w = build_walker(builder=builder, log=list(log), **opts)
    sim = Simulator(builder.Build())
    w.initialize(sim.get_mutable_context(), **initial_options(scn))
    sim.AdvanceTo(duration_s)
    ctx = sim.get_context()
    logs = {k: lg.FindLog(ctx).data().T.copy() for k, lg in w.loggers.items()}
    t = w.loggers["plant_state"].FindLog(ctx).sample_times().copy()
    hs = heel_strike_indices(logs["contact"][:, 0], scn.period_s)
    return RecordedWalk(t, logs, scn.period_s, opts["params"], t[hs])


@dataclass
class StanceReplay:
    """:func:`replay_stance`: per sample, one leg's stance stimulation (n, 11) and its modules (n, 7, 11)."""

    leg: str
    t: np.ndarray
    stimulation: np.ndarray
    recorded_stimulation: np.ndarray
    modules: np.ndarray  # rows walker.spinal.stance_reflexes.MODULES


def replay_stance(walk: RecordedWalk, leg: str = "left") -> StanceReplay:
    """One leg's :class:`walker.spinal.stance_reflexes.DelayedStanceReflexes` alone, its four inputs
    (muscle force, fibre length, body sensors, swing stimulation) the recorded ones of ``walk``,
    from its default (empty-delay-line) state like the walk's. Its stimulation equals the walk's
    in-loop stance output; ``modules`` holds the seven module contributions at every sample."""
    stance = DelayedStanceReflexes(leg, walk.period, walk.params)
    drv = BlockDriver(stance, walk.period)
    L = walk.logs
    n = len(walk.t)
    S = np.empty((n, N_MUSCLES // 2))
    mods = np.empty((n, 7, N_MUSCLES // 2))
    for k in range(n):
        drv.set(muscle_force=L["muscles.force"][k], fiber_length=L["muscles.fiber_length"][k], body_sensors=L["body_sensors"][k],
                swing_stimulation=L["stretch_reflex.stimulation"][k])
        S[k] = drv.output("stimulation")
        mods[k] = stance.modules(drv.context)
        drv.step()
    return StanceReplay(leg, walk.t, S, L[f"stance_reflexes_{leg}.stimulation"], mods)


def _index(names, name: str, what: str) -> int:
    if name not in names:
        raise ValueError(f"unknown {what} {name!r}; one of {', '.join(names)}")
    return names.index(name)
