"""Stance-leg spinal control and leg selection (MODEL_SPEC §4, §5 "Leg selection").

* :func:`stance_modules` / :func:`stance_stimulation` -- the five stance reflex modules of
  Song & Geyer (2015) as built in ``nmsRR.slx`` (§4.2), plus the coronal (hip ab/adductor)
  control and the basis stimuli: pure, numba-compiled kernels;
* :class:`StanceReflexes` -- the kernel as a stateless Drake block for ONE leg; its inputs
  are the already-delayed sensory signals of §4.1;
* :func:`add_stance_reflexes` -- wires the selections and the transport delays of §4.1 in
  front of a :class:`StanceReflexes` block;
* :class:`LegSelector` -- the Spinal Layer's two switches: per leg the stance or the swing
  stimulation (§5).

Both legs' stance reflexes run at all times (as in the original model); the selector
decides which leg's output reaches the muscles.

Latency budget of the stance delays
-----------------------------------
A signal read by a discrete block at ``t_k`` and held until ``t_{k+1}`` reaches the next
block one period late. A Drake ``DiscreteTimeDelay`` of ``n`` steps therefore delivers to
the muscles (whose update reads the stimulation at ``t_k``) a sample taken ``(n + 1)``
periods earlier. :func:`add_stance_reflexes` subtracts that period
(``latency_budget_periods = 1``): with a neural period ``h`` a delay ``Δ`` becomes
``Δ/h − 1`` steps, so the muscle update at ``t_k`` sees exactly ``x(t_k − Δ)``
(pinned by a ramp test in ``tests/test_walking_blocks.py``). All stance delays
(2.5, 5, 10, 17.5 ms) are multiples of 2.5 ms, hence the neural period must divide
2.5 ms *and* leave at least one step: 0.5 ms (or 1.25, 0.625, 0.25 ms ...) works, 1 ms
does not (a clear ``ValueError``).
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort
from pydrake.systems.primitives import MatrixGain

from .filters import transport_delay
from .params import LEGS, MUSCLES, N_MUSCLES, N_MUSCLES_LEG, muscle_constants, muscle_index, raw, reflex_parameters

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

# positions of the 13 body-frame sensors (§2.10) read by the stance reflexes
_TRUNK_ROT_SAG, _TRUNK_ROT_LAT, _TRUNK_VEL_SAG, _TRUNK_VEL_LAT = 9, 10, 11, 12


@njit(cache=True)
def _pos(x: float) -> float:
    """``[x]^+``."""
    return x if x > 0.0 else 0.0


@njit(cache=True)
def stance_modules(F_short, F_mid, F_long, l_mid, l_long, theta, omega, theta_lat, omega_lat, S_sw_c, p):
    r"""Contribution of every stance module to the 11 stimulations of one leg (MODEL_SPEC §4.2).

    Args (11-vectors in :data:`walker.params.MUSCLES` order, all already delayed, §4.1):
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
    return np.minimum(np.maximum(m.sum(axis=0), S_ST_MIN), S_ST_MAX)


class StanceReflexes(LeafSystem):
    r"""Stance-leg reflexes of one leg (MODEL_SPEC §4.2; Song & Geyer 2015, paper "Stance leg").

    .. math::

        S_{st,X} = \mathrm{clip}\Big(S_0 + \sum_{M1..M5} + \text{coronal},\;0.01,\;1\Big)

    (the laws, gains and delays are listed in :func:`stance_modules`). Stateless, direct
    feedthrough from every input. The inputs are the ALREADY-DELAYED signals of §4.1 (the
    transport delays are separate C++ blocks, see :func:`add_stance_reflexes`), in the
    reflex variables of §4.1 -- the signs are applied upstream:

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
        params: p1..p53 (default :func:`walker.params.reflex_parameters`); the speed study
            varies θ_ref = −p41.
    """

    def __init__(self, leg: str, params=None):
        super().__init__()
        if leg not in LEGS:
            raise ValueError(f"leg must be one of {LEGS}, got {leg!r}")
        self.leg = leg
        self.set_name(f"stance_reflexes_{leg}")
        self._p = np.array(reflex_parameters() if params is None else params, dtype=float)
        if self._p.shape != (53,):
            raise ValueError(f"params must hold p1..p53, got shape {self._p.shape}")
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
# wiring helper
# --------------------------------------------------------------------------------------
class StanceReflexWiring(NamedTuple):
    """What :func:`add_stance_reflexes` added: the block, its delays and its selections."""

    reflex: StanceReflexes
    #: ``DiscreteTimeDelay`` per block input (``force_short`` ... ``trunk_roll_rate``)
    delays: dict
    #: ``MatrixGain`` selections/sign maps feeding the delays (and the contralateral input)
    selectors: dict


def _leg_selection(leg: str, scale=None) -> np.ndarray:
    """11×22 matrix picking ``leg``'s muscles from a 22-vector (times ``scale``)."""
    M = np.zeros((N_MUSCLES_LEG, N_MUSCLES))
    cols = [muscle_index(leg, m) for m in MUSCLES]
    M[np.arange(N_MUSCLES_LEG), cols] = 1.0 if scale is None else np.asarray(scale, float)[cols]
    return M


def stance_delay_steps(delay: float, period: float, latency_budget_periods: int = 1) -> int:
    """Number of ``DiscreteTimeDelay`` steps for a stance delay (see the module docstring).

    Raises ``ValueError`` unless ``delay`` is a whole multiple of ``period`` leaving at
    least one step after the latency budget.
    """
    ratio = delay / period
    n = int(round(ratio))
    if abs(ratio - n) > 1e-9 or n - latency_budget_periods < 1:
        raise ValueError(
            f"stance-reflex delay {delay * 1e3:g} ms needs a neural period that divides 2.5 ms and "
            f"leaves >= 1 delay step after the {latency_budget_periods}-period latency budget "
            f"(the stance delays are 2.5, 5, 10 and 17.5 ms); period {period * 1e3:g} ms does not -- use 0.5 ms"
        )
    return n - latency_budget_periods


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
    latency_budget_periods: int = 1,
) -> StanceReflexWiring:
    """Add :class:`StanceReflexes` for ``leg`` with its selections and transport delays (§4.1).

    Args:
        builder: the diagram builder.
        leg: ``"left"`` or ``"right"``.
        period: neural period [s]; must divide 2.5 ms (e.g. 0.5 ms), see the module docstring.
        muscle_force: output port, F_mtu of all 22 muscles [N] (``MuscleBank.force``).
        fiber_length: output port, l_ce of all 22 muscles [m] (``MuscleBank.fiber_length``);
            normalised by l_opt here.
        body_sensors: output port, the FILTERED 13-vector body-frame sensors of §2.10
            (:func:`walker.gait.add_vestibular`); the stance reflexes read TrunkRot_sag,
            TrunkRot_lat and their rates (already LPF_0.01'd).
        swing_stimulation: output port, S_sw of all 22 muscles (``StretchReflex.stimulation``);
            the contralateral leg's 11 are fed undelayed.
        params: p1..p53 (default the optimised set).
        latency_budget_periods: periods of latency the surrounding discrete path adds (1:
            the muscles read the held delay output one period later); subtracted from each
            delay so that the muscle update sees each signal exactly Δ old.

    Returns:
        :class:`StanceReflexWiring` ``(reflex, delays, selectors)``.

    Signal flow (one C++ ``MatrixGain`` per selection, one ``DiscreteTimeDelay`` per input)::

        muscle_force[leg]        ─► delay 2.5 / 5 / 10 ms ─► force_short / force_mid / force_long
        fiber_length[leg]/l_opt  ─► delay 5 / 10 ms        ─► length_mid / length_long
        −TrunkRot_sag            ─► delay 17.5 ms          ─► trunk_pitch
        −TrunkRotVel_sag         ─► delay 2.5 ms           ─► trunk_pitch_rate
        s_X·TrunkRot_lat         ─► delay 17.5 ms          ─► trunk_roll
        s_X·TrunkRotVel_lat      ─► delay 2.5 ms           ─► trunk_roll_rate
        swing_stimulation[c(leg)]                          ─► contralateral_swing_stimulation
    """
    if leg not in LEGS:
        raise ValueError(f"leg must be one of {LEGS}, got {leg!r}")
    steps = {d: stance_delay_steps(d, period, latency_budget_periods) for d in (DELAY_SHORT, DELAY_MID, DELAY_LONG, DELAY_TRUNK)}
    other = LEGS[1 - LEGS.index(leg)]
    s = LATERAL_SIGN[leg]
    reflex = builder.AddSystem(StanceReflexes(leg, params))

    def trunk_row(slot: int, sign: float) -> np.ndarray:
        row = np.zeros((1, 13))
        row[0, slot] = sign
        return row

    selectors = {
        "force": MatrixGain(_leg_selection(leg)),
        "length": MatrixGain(_leg_selection(leg, 1.0 / muscle_constants().l_opt)),
        "trunk_pitch": MatrixGain(trunk_row(_TRUNK_ROT_SAG, -1.0)),
        "trunk_pitch_rate": MatrixGain(trunk_row(_TRUNK_VEL_SAG, -1.0)),
        "trunk_roll": MatrixGain(trunk_row(_TRUNK_ROT_LAT, s)),
        "trunk_roll_rate": MatrixGain(trunk_row(_TRUNK_VEL_LAT, s)),
        "contralateral_swing_stimulation": MatrixGain(_leg_selection(other)),
    }
    for name, sys in selectors.items():
        sys.set_name(f"stance_{leg}_select_{name}")
        builder.AddSystem(sys)
    builder.Connect(muscle_force, selectors["force"].get_input_port())
    builder.Connect(fiber_length, selectors["length"].get_input_port())
    for name in ("trunk_pitch", "trunk_pitch_rate", "trunk_roll", "trunk_roll_rate"):
        builder.Connect(body_sensors, selectors[name].get_input_port())
    builder.Connect(swing_stimulation, selectors["contralateral_swing_stimulation"].get_input_port())
    builder.Connect(
        selectors["contralateral_swing_stimulation"].get_output_port(),
        reflex.GetInputPort("contralateral_swing_stimulation"),
    )

    # (block input, selector, delay [s])
    plan = (
        ("force_short", "force", DELAY_SHORT),
        ("force_mid", "force", DELAY_MID),
        ("force_long", "force", DELAY_LONG),
        ("length_mid", "length", DELAY_MID),
        ("length_long", "length", DELAY_LONG),
        ("trunk_pitch", "trunk_pitch", DELAY_TRUNK),
        ("trunk_pitch_rate", "trunk_pitch_rate", DELAY_SHORT),
        ("trunk_roll", "trunk_roll", DELAY_TRUNK),
        ("trunk_roll_rate", "trunk_roll_rate", DELAY_SHORT),
    )
    delays = {}
    for port, sel, delay in plan:
        size = selectors[sel].get_output_port().size()
        d = transport_delay(steps[delay] * period, size, period)
        d.set_name(f"stance_{leg}_{port}_delay_{delay * 1e3:g}ms")
        builder.AddSystem(d)
        builder.Connect(selectors[sel].get_output_port(), d.get_input_port())
        builder.Connect(d.get_output_port(), reflex.GetInputPort(port))
        delays[port] = d
    return StanceReflexWiring(reflex, delays, selectors)


# --------------------------------------------------------------------------------------
# leg selection
# --------------------------------------------------------------------------------------
class LegSelector(LeafSystem):
    """The Spinal Layer's switches (MODEL_SPEC §5 "Leg selection").

    .. math::

        S_L = \\begin{cases} S_{st,L} & \\text{LeftRight} \\\\ S_{sw,L} & \\text{else}\\end{cases},\\qquad
        S_R = \\begin{cases} S_{sw,R} & \\text{LeftRight} \\\\ S_{st,R} & \\text{else}\\end{cases}

    Inputs ``stance_stimulation_left`` (11), ``stance_stimulation_right`` (11),
    ``swing_stimulation`` (22, left then right), ``left_stance`` (1: the FSM's LeftRight
    flag, 1 ⇔ left leg in stance; > 0.5 counts as true). Output ``stimulation`` (22).
    Stateless, direct feedthrough from every input.
    """

    def __init__(self):
        super().__init__()
        n = N_MUSCLES_LEG
        self.stance_stimulation_left_port = self.DeclareVectorInputPort("stance_stimulation_left", n)
        self.stance_stimulation_right_port = self.DeclareVectorInputPort("stance_stimulation_right", n)
        self.swing_stimulation_port = self.DeclareVectorInputPort("swing_stimulation", N_MUSCLES)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.stimulation_port = self.DeclareVectorOutputPort("stimulation", N_MUSCLES, self._CalcStimulation)

    def _CalcStimulation(self, context, output):
        n = N_MUSCLES_LEG
        s = self.swing_stimulation_port.Eval(context).copy()
        if self.left_stance_port.Eval(context)[0] > 0.5:
            s[:n] = self.stance_stimulation_left_port.Eval(context)
        else:
            s[n:] = self.stance_stimulation_right_port.Eval(context)
        output.SetFromVector(s)
