"""Stance-leg spinal control (MODEL_SPEC §4).

* :func:`stance_modules` / :func:`stance_stimulation` -- the five stance reflex modules of
  Song & Geyer (2015) as built in ``nmsRR.slx`` (§4.2), plus the coronal (hip ab/adductor)
  control and the basis stimuli: pure, numba-compiled kernels;
* :class:`StanceReflexes` -- the kernel as a stateless Drake block for ONE leg whose inputs
  are the already-delayed sensory signals of §4.1 (for analysing the law on its own);
* :class:`DelayedStanceReflexes` -- the block of the walking diagram: the same law behind the
  transport delays of §4.1, held as a ring buffer in its discrete state;
  :func:`add_stance_reflexes` adds and connects one.

Both legs' stance reflexes run at all times (as in the original model); the selector
(:class:`walker.spinal.leg_selector.LegSelector`, §5) decides which leg's output reaches the
muscles.

Transport delays of a discrete model
------------------------------------
Every stance source (muscles, vestibular filters) is a discrete block of the neural period
``h`` whose output is held between updates. The transport delay ``Δ`` of §4.1 (2.5, 5, 10,
17.5 ms) is therefore realised exactly as "the held value at ``t_k − Δ``" for a consumer
updating at ``t_k`` (the muscles): with 1 ms that is the sample of ``t_{k−3}`` for 2.5 ms and
of ``t_{k−18}`` for 17.5 ms (:func:`stance_delay_steps`; pinned by a ramp test in
``tests/test_walking_blocks.py``). A finer delay grid than ``h`` cannot add information the
held sources do not carry.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort

from ..sensors.layout import N_BODY, TRUNK_ROT_LAT, TRUNK_ROT_SAG, TRUNK_ROT_VEL_LAT, TRUNK_ROT_VEL_SAG

from ..model.params import LEGS, MUSCLES, N_MUSCLES, N_MUSCLES_LEG, muscle_constants, raw, reflex_parameters

_CLIP = raw()["muscles"]["shared"]["stance_stim_clip"]
#: stance stimulation limits (§4.2 "Final")
S_ST_MIN, S_ST_MAX = float(_CLIP[0]), float(_CLIP[1])

_DELAYS = raw()["control"]["delays_s"]
#: transport delays of §4.1 [s]
DELAY_SHORT = float(_DELAYS["short"])  # 2.5 ms: F_GLU, F_HAM, F_HAB, trunk rates
DELAY_MID = float(_DELAYS["mid"])  # 5 ms: F_VAS, l_BFSH
DELAY_LONG = float(_DELAYS["long"])  # 10 ms: F_GAS, F_SOL, l_TA
DELAY_TRUNK = float(_DELAYS["longloop"]) / 2 + DELAY_SHORT  # 17.5 ms: trunk angles

#: rows of :func:`stance_modules`
MODULES = (
    "basis",  # p1..p9 (HFL..TA) and the coronal basis p27 (HAB), p28 (HAD)
    "M1_compliant_leg",
    "M2_knee_overextension",
    "M3_trunk_balance",
    "M4_swing_compensation",
    "M5_ankle_flexion",
    "coronal",  # HAB/HAD force, trunk-roll and swing-compensation terms (p29..p35)
)
N_MODULES = len(MODULES)

#: leg sign of the lateral trunk signals, θ_lat,X = s_X · TrunkRot_lat (§4.1)
LATERAL_SIGN = {"left": -1.0, "right": 1.0}

# muscle slots in an 11-vector (compile-time constants for numba)
HAB, HAD, HFL, GLU, HAM, RF, VAS, BFSH, GAS, SOL, TA = (
    MUSCLES.index(m) for m in ("HAB", "HAD", "HFL", "GLU", "HAM", "RF", "VAS", "BFSH", "GAS", "SOL", "TA")
)

@njit(cache=True)
def _pos(x: float) -> float:
    """``[x]^+``."""
    return x if x > 0.0 else 0.0


@njit(cache=True)
def stance_modules(F_short, F_mid, F_long, l_mid, l_long, theta, omega, theta_lat, omega_lat, S_sw_c, p):
    r"""Contribution of every stance module to the 11 stimulations of one leg (MODEL_SPEC §4.2).

    Args (11-vectors in :data:`walker.model.params.MUSCLES` order, all already delayed, §4.1):
        F_short: F_mtu [N] delayed 2.5 ms (GLU, HAM, HAB are read).
        F_mid: F_mtu [N] delayed 5 ms (VAS).
        F_long: F_mtu [N] delayed 10 ms (GAS, SOL).
        l_mid: l_ce/l_opt [-] delayed 5 ms (BFSH).
        l_long: l_ce/l_opt [-] delayed 10 ms (TA).
        theta: trunk pitch θ = −TrunkRot_sag [rad], forward +, delayed 17.5 ms.
        omega: trunk pitch rate ω = −TrunkRotVel_sag [rad/s], delayed 2.5 ms.
        theta_lat: θ_lat,X = s_X·TrunkRot_lat [rad] (s_L = −1, s_R = +1), delayed 17.5 ms.
        omega_lat: ω_lat,X = s_X·TrunkRotVel_lat [rad/s], delayed 2.5 ms.
        S_sw_c: swing stimulation of the CONTRALATERAL leg after its [0.001, 1] clip, undelayed.
        p: the 53 reflex parameters, ``p[i-1]`` = p_i.

    Returns:
        ``(7, 11)`` array, rows :data:`MODULES`. Positive parts ``[·]^+`` are applied where
        §4.2 writes them and nowhere else (M4 and M5 may be negative).
    """
    out = np.zeros((7, 11))
    # ---- basis: p1..p9 -> [HFL, GLU, HAM, RF, VAS, BFSH, GAS, SOL, TA]; coronal p27, p28
    b = out[0]
    b[HFL], b[GLU], b[HAM], b[RF], b[VAS] = p[0], p[1], p[2], p[3], p[4]
    b[BFSH], b[GAS], b[SOL], b[TA] = p[5], p[6], p[7], p[8]
    b[HAB], b[HAD] = p[26], p[27]  # S0_HAB = p27, S0_HAD = p28
    # ---- M1 compliant leg: positive force feedback (Golgi tendon organs)
    m1 = out[1]
    m1[GLU] = p[9] * F_short[GLU]  # F_GLU -> GLU, 2.5 ms, G_GLU = p10 [1/N]
    m1[VAS] = p[10] * F_mid[VAS]  # F_VAS -> VAS, 5 ms,   G_VAS = p11 [1/N]
    m1[SOL] = p[11] * F_long[SOL]  # F_SOL -> SOL, 10 ms,  G_SOL = p12 [1/N]
    # ---- M2 knee overextension prevention
    m2 = out[2]
    m2[HAM] = p[12] * F_short[HAM]  # F_HAM -> HAM, 2.5 ms, G_HAM = p13 [1/N]
    m2[VAS] = -p[14] * _pos(l_mid[BFSH] - p[13])  # l_BFSH -| VAS, 5 ms, gain p15, offset p14 [l_opt]
    m2[BFSH] = p[16] * _pos(l_mid[BFSH] - p[15])  # l_BFSH -> BFSH, 5 ms, gain p17, offset p16 [l_opt]
    m2[GAS] = p[17] * F_long[GAS]  # F_GAS -> GAS, 10 ms, G_GAS = p18 [1/N]
    # ---- M3 trunk balance: PD on the trunk pitch error e = θ − θ_ref, θ_ref = −p41
    m3 = out[3]
    e = theta - (-p[40])
    m3[HFL] = _pos(-p[18] * e - p[19] * omega)  # θ (17.5 ms), ω (2.5 ms) -> HFL, kp = p19, kd = p20
    g = p[20] * e + p[21] * omega  # kp = p21, kd = p22
    m3[GLU] = _pos(g)  # -> GLU
    m3[HAM] = _pos(p[22] * g)  # -> HAM, ratio p23
    # ---- M4 swing-leg interaction compensation: contralateral swing stimulation, undelayed
    m4 = out[4]
    m4[HFL] = p[35] * S_sw_c[GLU] + p[36] * S_sw_c[HAM]  # S_sw,c GLU, HAM -> HFL, p36, p37
    m = p[37] * S_sw_c[HFL] + p[38] * S_sw_c[RF]  # S_sw,c HFL, RF -> GLU, p38, p39
    m4[GLU] = m
    m4[HAM] = p[39] * m  # -> HAM, ratio p40
    # ---- M5 ankle flexion (p25 < 0 in the optimised set: in practice only inhibits TA)
    m5 = out[5]
    m5[TA] = p[24] * _pos(l_long[TA] - p[23]) - p[25] * F_long[SOL]  # l_TA (10 ms) gain p25 offset p24; F_SOL -| TA p26
    # ---- coronal: hip abductor / adductor control
    c = out[6]
    c[HAB] = (
        p[28] * F_short[HAB]  # F_HAB -> HAB, 2.5 ms, G_HAB = p29 [1/N]
        + _pos(-p[29] * theta_lat - p[30] * omega_lat)  # θ_lat (17.5 ms), ω_lat (2.5 ms) -> HAB, kp p30, kd p31
        + p[33] * S_sw_c[HAB]  # S_sw,c HAB -> HAB, p34
    )
    c[HAD] = (
        _pos(p[31] * theta_lat + p[32] * omega_lat)  # θ_lat, ω_lat -> HAD, kp p32, kd p33
        + p[34] * S_sw_c[HAD]  # S_sw,c HAD -> HAD, p35
    )
    # RF: basis p4 only (no reflex in stance)
    return out


@njit(cache=True)
def stance_stimulation(F_short, F_mid, F_long, l_mid, l_long, theta, omega, theta_lat, omega_lat, S_sw_c, p):
    """``S_st = clip(basis + Σ modules, 0.01, 1)`` (MODEL_SPEC §4.2); arguments as
    :func:`stance_modules`. Returns the 11 stance stimulations of one leg."""
    m = stance_modules(F_short, F_mid, F_long, l_mid, l_long, theta, omega, theta_lat, omega_lat, S_sw_c, p)
    # = np.minimum(np.maximum(m.sum(axis=0), S_ST_MIN), S_ST_MAX) in numba's order (rows summed from 0.0,
    # NaN kept), as loops: the axis sum and the ufuncs cost seconds to compile
    out = np.zeros(11)
    for k in range(m.shape[0]):
        for i in range(11):
            out[i] += m[k, i]
    for i in range(11):
        if out[i] < S_ST_MIN:
            out[i] = S_ST_MIN
        if out[i] > S_ST_MAX:
            out[i] = S_ST_MAX
    return out


def _leg_and_params(leg: str, params) -> tuple:
    """Checked ``(leg, p1..p53 array)`` of a stance block (default: the optimised set)."""
    if leg not in LEGS:
        raise ValueError(f"leg must be one of {LEGS}, got {leg!r}")
    p = np.array(reflex_parameters() if params is None else params, dtype=float)
    if p.shape != (53,):
        raise ValueError(f"params must hold p1..p53, got shape {p.shape}")
    return leg, p


class StanceReflexes(LeafSystem):
    r"""Stance-leg reflexes of one leg (MODEL_SPEC §4.2; Song & Geyer 2015, paper "Stance leg").

    .. math::

        S_{st,X} = \mathrm{clip}\Big(S_0 + \sum_{M1..M5} + \text{coronal},\;0.01,\;1\Big)

    (the laws, gains and delays are listed in :func:`stance_modules`). Stateless, direct
    feedthrough from every input. The inputs are the ALREADY-DELAYED signals of §4.1, in the
    reflex variables of §4.1 -- the signs are applied upstream (the walking diagram uses
    :class:`DelayedStanceReflexes` instead, which holds the delays as a ring buffer in its
    discrete state and evaluates the same law; this block is for analysing the law alone):

    ========================================  ====  =================================================
    port                                      size  content
    ========================================  ====  =================================================
    ``force_short``                           11    F_mtu [N] of this leg, delayed 2.5 ms
    ``force_mid``                             11    F_mtu [N], delayed 5 ms
    ``force_long``                            11    F_mtu [N], delayed 10 ms
    ``length_mid``                            11    l_ce/l_opt [-], delayed 5 ms
    ``length_long``                           11    l_ce/l_opt [-], delayed 10 ms
    ``trunk_pitch``                           1     θ = −TrunkRot_sag [rad] (forward +), 17.5 ms
    ``trunk_pitch_rate``                      1     ω = −TrunkRotVel_sag [rad/s], 2.5 ms
    ``trunk_roll``                            1     θ_lat,X = s_X·TrunkRot_lat [rad], 17.5 ms
    ``trunk_roll_rate``                       1     ω_lat,X = s_X·TrunkRotVel_lat [rad/s], 2.5 ms
    ``contralateral_swing_stimulation``       11    S_sw of the other leg (clipped, undelayed)
    ========================================  ====  =================================================

    with the leg sign s_L = −1, s_R = +1, so θ_lat,X > 0 means that the hip of leg X is the
    lower one (TrunkRot_lat > 0 = right hip lower, §2.10): the stance HAD is excited when
    the trunk rolls toward the stance side, the stance HAB when it rolls away. Each
    muscle picks the delay class §4.1 assigns to it; the other entries of each 11-vector
    are ignored.

    Output ``stimulation`` (11): S_st,X in [0.01, 1].

    Args:
        leg: ``"left"`` or ``"right"`` (names the block; the law is the same for both legs).
        params: p1..p53 (default :func:`walker.model.params.reflex_parameters`); the speed study
            varies θ_ref = −p41.
    """

    def __init__(self, leg: str, params=None):
        super().__init__()
        self.leg, self._p = _leg_and_params(leg, params)
        self.set_name(f"stance_reflexes_{leg}")
        n = N_MUSCLES_LEG
        self.force_short_port = self.DeclareVectorInputPort("force_short", n)
        self.force_mid_port = self.DeclareVectorInputPort("force_mid", n)
        self.force_long_port = self.DeclareVectorInputPort("force_long", n)
        self.length_mid_port = self.DeclareVectorInputPort("length_mid", n)
        self.length_long_port = self.DeclareVectorInputPort("length_long", n)
        self.trunk_pitch_port = self.DeclareVectorInputPort("trunk_pitch", 1)
        self.trunk_pitch_rate_port = self.DeclareVectorInputPort("trunk_pitch_rate", 1)
        self.trunk_roll_port = self.DeclareVectorInputPort("trunk_roll", 1)
        self.trunk_roll_rate_port = self.DeclareVectorInputPort("trunk_roll_rate", 1)
        self.contralateral_swing_stimulation_port = self.DeclareVectorInputPort("contralateral_swing_stimulation", n)
        self.stimulation_port = self.DeclareVectorOutputPort("stimulation", n, self._CalcStimulation)

    @property
    def params(self) -> np.ndarray:
        return self._p.copy()

    def _inputs(self, context):
        return (
            self.force_short_port.Eval(context),
            self.force_mid_port.Eval(context),
            self.force_long_port.Eval(context),
            self.length_mid_port.Eval(context),
            self.length_long_port.Eval(context),
            float(self.trunk_pitch_port.Eval(context)[0]),
            float(self.trunk_pitch_rate_port.Eval(context)[0]),
            float(self.trunk_roll_port.Eval(context)[0]),
            float(self.trunk_roll_rate_port.Eval(context)[0]),
            self.contralateral_swing_stimulation_port.Eval(context),
        )

    def modules(self, context) -> np.ndarray:
        """The ``(7, 11)`` module contributions (:func:`stance_modules`) at ``context``."""
        return stance_modules(*self._inputs(context), self._p)

    def _CalcStimulation(self, context, output):
        output.SetFromVector(stance_stimulation(*self._inputs(context), self._p))


# --------------------------------------------------------------------------------------
# the delayed block of the walking diagram
# --------------------------------------------------------------------------------------
#: the delay class of each stance signal (§4.1), in the order of a buffer row
DELAY_OF_CLASS = {"short": DELAY_SHORT, "mid": DELAY_MID, "long": DELAY_LONG, "trunk": DELAY_TRUNK}
#: layout of one row of the sensory ring buffer: this leg's F_mtu (11), l_ce/l_opt (11), θ, ω, θ_lat, ω_lat
ROW_SIZE = 2 * N_MUSCLES_LEG + 4


def stance_delay_steps(delay: float, period: float) -> int:
    """Ring-buffer look-back (in periods) that delivers a held signal ``delay`` late.

    Every source of the stance reflexes (muscles, vestibular filters) is a discrete block of
    the same ``period`` whose output is held between its updates (zero-order hold, ZOH). A
    consumer updating at ``t_k`` must read the held source value at ``t_k − Δ``, i.e. the
    sample of ``t_j`` with ``j = k − ⌈Δ/h⌉``. The reflex block samples its inputs at its own
    update (one period old, the value held since the previous update) and its output is read
    by the muscles one update later, so the newest buffered row at ``t_k`` is ``s_{k−2}``:
    the look-back is ``⌈Δ/h⌉ − 2`` rows. ``Δ`` must exceed the period.

    >>> [stance_delay_steps(d, 1e-3) for d in (0.0025, 0.005, 0.010, 0.0175)]
    [1, 3, 8, 16]
    """
    n = int(math.ceil(delay / period - 1e-9))
    if n < 2:
        raise ValueError(
            f"stance-reflex delay {delay * 1e3:g} ms must exceed the neural period {period * 1e3:g} ms "
            f"(the stance delays are 2.5, 5, 10 and 17.5 ms; use a period below 2.5 ms)"
        )
    return n - 2


@njit(cache=True)
def _push_row(x, row):
    """Ring buffer ``x = [next slot, rows...]``: write ``row`` at the next slot (in place)."""
    depth = (x.shape[0] - 1) // row.shape[0]
    k = int(x[0])
    n = row.shape[0]
    for i in range(n):
        x[1 + k * n + i] = row[i]
    x[0] = (k + 1) % depth


@njit(cache=True)
def _sensory_row(F, l_ce, body, first, inv_lopt, lat_sign):
    """This leg's buffer row from the raw 22-/13-vectors (§4.1 signs applied)."""
    n = N_MUSCLES_LEG
    row = np.empty(ROW_SIZE)
    for i in range(n):
        row[i] = F[first + i]
        row[n + i] = l_ce[first + i] * inv_lopt[i]
    row[2 * n] = -body[TRUNK_ROT_SAG]  # θ = −TrunkRot_sag
    row[2 * n + 1] = -body[TRUNK_ROT_VEL_SAG]  # ω = −TrunkRotVel_sag
    row[2 * n + 2] = lat_sign * body[TRUNK_ROT_LAT]  # θ_lat,X = s_X·TrunkRot_lat
    row[2 * n + 3] = lat_sign * body[TRUNK_ROT_VEL_LAT]  # ω_lat,X = s_X·TrunkRotVel_lat
    return row


@njit(cache=True)
def _push_sensors(x, F, l_ce, body, first, inv_lopt, lat_sign, empty):
    """Next ring-buffer state: ``x`` with this period's row appended (zeros if ``empty``)."""
    out = x.copy()
    _push_row(out, np.zeros(ROW_SIZE) if empty else _sensory_row(F, l_ce, body, first, inv_lopt, lat_sign))
    return out


@njit(cache=True)
def _delayed_signals(x, backs):
    """The nine delayed signals (§4.1) from the ring buffer ``x``; ``backs`` = look-back rows
    of the [short, mid, long, trunk] classes. Returns ``(F_short, F_mid, F_long, l_mid,
    l_long, [θ, ω, θ_lat, ω_lat])``."""
    n = N_MUSCLES_LEG
    w = ROW_SIZE
    depth = (x.shape[0] - 1) // w
    newest = (int(x[0]) - 1) % depth

    def row(b):
        k = (newest - b) % depth
        return x[1 + k * w:1 + (k + 1) * w]

    rs, rm, rl, rt = row(backs[0]), row(backs[1]), row(backs[2]), row(backs[3])
    trunk = np.empty(4)
    trunk[0], trunk[1], trunk[2], trunk[3] = rt[2 * n], rs[2 * n + 1], rt[2 * n + 2], rs[2 * n + 3]
    return rs[:n], rm[:n], rl[:n], rm[n:2 * n], rl[n:2 * n], trunk


@njit(cache=True)
def _delayed_stimulation(x, backs, S_sw, other_first, p):
    F_s, F_m, F_l, l_m, l_l, tr = _delayed_signals(x, backs)
    return stance_stimulation(F_s, F_m, F_l, l_m, l_l, tr[0], tr[1], tr[2], tr[3], S_sw[other_first:other_first + 11], p)


class DelayedStanceReflexes(LeafSystem):
    r"""One leg's stance reflexes WITH their transport delays (MODEL_SPEC §4.1–4.2), the block
    the walking diagram uses: the delays of §4.1 as a ring buffer in the block's discrete
    state (as the Simulink reflex subsystem holds its Transport Delay blocks), the law of
    :class:`StanceReflexes` (:func:`stance_stimulation`) on the delayed signals.

    Inputs (raw, undelayed): ``muscle_force`` (22) F_mtu [N] (``MuscleBank.force``),
    ``fiber_length`` (22) l_ce [m] (normalised by l_opt here), ``body_sensors`` (13, the
    filtered §2.10 vector of :func:`walker.sensors.vestibular.add_vestibular`; TrunkRot_sag/lat and their
    rates are read) and ``swing_stimulation`` (22, ``StretchReflex.stimulation``: the
    contralateral 11 enter M4 and the coronal law undelayed).

    Outputs: ``stimulation`` (11) S_st in [0.01, 1] -- from the buffer (state) and the
    swing stimulation (the only direct feedthrough); ``delayed_signals`` (59) -- what the
    law reads, ``[F_short, F_mid, F_long, l_mid, l_long (11 each), θ, ω, θ_lat, ω_lat]``, for
    logging and tests.

    Timing: every ``period`` the block appends the held inputs to its buffer (at ``t = 0`` a
    row of zeros: nothing was held before the start); the muscles, updating at ``t_k``, then see each signal exactly as
    held at ``t_k − Δ`` (2.5, 5, 10 or 17.5 ms; :func:`stance_delay_steps`), and 0 for
    ``t_k < Δ`` (the Transport Delay's initial output). Exact for sources of the same
    period, which all stance sources are.
    """

    def __init__(self, leg: str, period: float, params=None):
        super().__init__()
        self.leg, self._p = _leg_and_params(leg, params)
        self.set_name(f"stance_reflexes_{leg}")
        self._period = float(period)
        self.backs = np.array([stance_delay_steps(DELAY_OF_CLASS[c], period) for c in ("short", "mid", "long", "trunk")],
                              dtype=np.int64)
        self.depth = int(self.backs.max()) + 1
        self._first = LEGS.index(leg) * N_MUSCLES_LEG
        self._other_first = (1 - LEGS.index(leg)) * N_MUSCLES_LEG
        self._inv_lopt = 1.0 / muscle_constants().l_opt[self._first:self._first + N_MUSCLES_LEG]
        self._lat_sign = LATERAL_SIGN[leg]
        self.muscle_force_port = self.DeclareVectorInputPort("muscle_force", N_MUSCLES)
        self.fiber_length_port = self.DeclareVectorInputPort("fiber_length", N_MUSCLES)
        self.body_sensors_port = self.DeclareVectorInputPort("body_sensors", N_BODY)
        self.swing_stimulation_port = self.DeclareVectorInputPort("swing_stimulation", N_MUSCLES)
        self._xd = self.DeclareDiscreteState(np.zeros(1 + self.depth * ROW_SIZE))
        # offset 0, not one period: periodic events of one period and offset are simultaneous
        # only if their time grids are identical (offset h gives h + k h, off by an ulp)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._DoUpdate)
        self.stimulation_port = self.DeclareVectorOutputPort(
            "stimulation", N_MUSCLES_LEG, self._CalcStimulation,
            prerequisites_of_calc={self.xd_ticket(), self.swing_stimulation_port.ticket()},
        )
        self.delayed_signals_port = self.DeclareVectorOutputPort(
            "delayed_signals", 5 * N_MUSCLES_LEG + 4, self._CalcDelayed, prerequisites_of_calc={self.xd_ticket()}
        )

    @property
    def params(self) -> np.ndarray:
        return self._p.copy()

    @property
    def period(self) -> float:
        return self._period

    def _DoUpdate(self, context, discrete_state):
        # the update at t = 0 reads what the sources held before t = 0: the delay line
        # starts empty instead (the Transport Delay's initial output 0, §4.1)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(_push_sensors(
            context.get_discrete_state(self._xd).get_value(), self.muscle_force_port.Eval(context),
            self.fiber_length_port.Eval(context), self.body_sensors_port.Eval(context), self._first, self._inv_lopt,
            self._lat_sign, context.get_time() < 0.5 * self._period))

    def _CalcStimulation(self, context, output):
        x = context.get_discrete_state(self._xd).get_value()
        output.SetFromVector(_delayed_stimulation(x, self.backs, self.swing_stimulation_port.Eval(context),
                                                  self._other_first, self._p))

    def _CalcDelayed(self, context, output):
        F_s, F_m, F_l, l_m, l_l, tr = _delayed_signals(context.get_discrete_state(self._xd).get_value(), self.backs)
        output.SetFromVector(np.concatenate([F_s, F_m, F_l, l_m, l_l, tr]))

    def modules(self, context) -> np.ndarray:
        """The ``(7, 11)`` module contributions (:func:`stance_modules`) at ``context``."""
        F_s, F_m, F_l, l_m, l_l, tr = _delayed_signals(context.get_discrete_state(self._xd).get_value(), self.backs)
        S_sw = self.swing_stimulation_port.Eval(context)
        return stance_modules(F_s, F_m, F_l, l_m, l_l, tr[0], tr[1], tr[2], tr[3],
                              S_sw[self._other_first:self._other_first + N_MUSCLES_LEG], self._p)


def add_stance_reflexes(
    builder: DiagramBuilder,
    leg: str,
    period: float,
    *,
    muscle_force: OutputPort,
    fiber_length: OutputPort,
    body_sensors: OutputPort,
    swing_stimulation: OutputPort,
    params=None,
) -> DelayedStanceReflexes:
    """Add :class:`DelayedStanceReflexes` for ``leg`` and connect its four raw inputs (§4.1).

    Args:
        builder: the diagram builder.
        leg: ``"left"`` or ``"right"``.
        period: neural period [s], the period of the sources (muscles, vestibular filters).
        muscle_force: output port, F_mtu of all 22 muscles [N] (``MuscleBank.force``).
        fiber_length: output port, l_ce of all 22 muscles [m] (``MuscleBank.fiber_length``).
        body_sensors: output port, the FILTERED 13-vector body-frame sensors of §2.10.
        swing_stimulation: output port, S_sw of all 22 muscles (``StretchReflex.stimulation``).
        params: p1..p53 (default the optimised set).
    """
    reflex = builder.AddSystem(DelayedStanceReflexes(leg, period, params))
    builder.Connect(muscle_force, reflex.muscle_force_port)
    builder.Connect(fiber_length, reflex.fiber_length_port)
    builder.Connect(body_sensors, reflex.body_sensors_port)
    builder.Connect(swing_stimulation, reflex.swing_stimulation_port)
    return reflex
