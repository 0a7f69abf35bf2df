"""Walking-specific blocks against MODEL_SPEC §2.7, §2.10, §4, §5, §6.1–6.3:
stance reflexes (module by module), their delays, leg selection, the gait state machine,
balance targets, vestibular sensors and contact flags, and every block's feedthrough."""
from __future__ import annotations

import math

import numpy as np
import pytest
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from walker.body.plant import add_body
from walker.sensors.contact import ContactSensor
from walker.sensors.vestibular import Vestibular, add_vestibular
from walker.spinal.leg_selector import LegSelector
from walker.supraspinal.balance import BalanceControl, balance_filter_inputs
from walker.supraspinal.state_machine import GaitStateMachine
from walker.model.params import MUSCLES, N_MUSCLES, initial_joint_angles, mat_file, muscle_constants, raw, reflex_parameters
from walker.spinal.stance_reflexes import (
    MODULES,
    StanceReflexes,
    add_stance_reflexes,
    stance_delay_steps,
    stance_modules,
    stance_stimulation,
)

P = reflex_parameters()
IC = raw()["initial_conditions"]["trunk"]
H = 5e-4  # neural period [s]
M = {m: MUSCLES.index(m) for m in MUSCLES}
ROW = {name: i for i, name in enumerate(MODULES)}


def p(i: int) -> float:
    """p_i of MODEL_SPEC §4.3 (1-based)."""
    return float(P[i - 1])


def test_the_gains_used_below_are_the_optimised_set():
    """Spot-check the parameter table of §4.3 (the values the hand computations use)."""
    expected = {1: 0.000466988281946, 10: 0.000284465532182668, 14: 1.845748566401275, 25: -0.136101612968966,
                30: 3.562773360693282, 40: 1.303837761265876, 41: -0.127747894780279, 50: 0.4372, 53: 3.1154}
    for i, v in expected.items():
        assert p(i) == v


def _feedthrough(system) -> dict:
    return {
        (system.get_input_port(i).get_name(), system.get_output_port(o).get_name()): system.HasDirectFeedthrough(i, o)
        for i in range(system.num_input_ports())
        for o in range(system.num_output_ports())
    }


# --------------------------------------------------------------------------------------
# stance reflexes, §4.2 -- one test per module, with distinct values in every slot so a
# module reading the wrong muscle or the wrong delay class shows up
# --------------------------------------------------------------------------------------
K = np.arange(11, dtype=float)


def _inputs(**over):
    x = dict(
        F_short=100.0 * (K + 1) + 0.25,  # [N]; the fraction marks the delay class
        F_mid=100.0 * (K + 1) + 0.5,
        F_long=100.0 * (K + 1) + 0.75,
        l_mid=0.5 + 0.01 * K,  # l_ce / l_opt
        l_long=0.6 + 0.01 * K,
        theta=0.0, omega=0.0, theta_lat=0.0, omega_lat=0.0,
        S_sw_c=0.02 * (K + 1),
    )
    x.update(over)
    return x


def _modules(**over):
    x = _inputs(**over)
    return stance_modules(x["F_short"], x["F_mid"], x["F_long"], x["l_mid"], x["l_long"], x["theta"], x["omega"],
                          x["theta_lat"], x["omega_lat"], x["S_sw_c"], P)


def _only(row, values: dict):
    """Assert that ``row`` is zero except for ``values`` {muscle: value}."""
    expected = np.zeros(11)
    for m, v in values.items():
        expected[M[m]] = v
    np.testing.assert_allclose(row, expected, rtol=1e-13, atol=1e-15)


def test_basis_stimuli():
    """p1..p9 for [HFL, GLU, HAM, RF, VAS, BFSH, GAS, SOL, TA]; p27, p28 for HAB, HAD."""
    row = _modules()[ROW["basis"]]
    _only(row, {"HFL": 0.000466988281946, "GLU": 0.00466883690863, "HAM": 0.041277347641782,
                "RF": 0.000164962915229, "VAS": 0.060635070766417, "BFSH": 0.002287271574592,
                "GAS": 0.005735783172162, "SOL": 0.002112937585666, "TA": 0.009377630083262,
                "HAB": 0.005061548668064, "HAD": 0.001880952131348})


def test_m1_compliant_leg_positive_force_feedback():
    """S_GLU += p10 F_GLU (2.5 ms), S_VAS += p11 F_VAS (5 ms), S_SOL += p12 F_SOL (10 ms)."""
    row = _modules()[ROW["M1_compliant_leg"]]
    # F_GLU,short = 100·4 + 0.25, F_VAS,mid = 100·7 + 0.5, F_SOL,long = 100·10 + 0.75
    _only(row, {"GLU": 0.000284465532182668 * 400.25, "VAS": 0.000778987977161135 * 700.5,
                "SOL": 0.000270358298897194 * 1000.75})
    assert row[M["GLU"]] == pytest.approx(0.11385733, rel=1e-7)


@pytest.mark.parametrize("l_bfsh", [2.0, 1.0])
def test_m2_knee_overextension(l_bfsh):
    """S_HAM += p13 F_HAM; S_VAS −= p15 [l_BFSH − p14]^+; S_BFSH += p17 [l_BFSH − p16]^+;
    S_GAS += p18 F_GAS (HAM 2.5 ms, BFSH length 5 ms, GAS 10 ms)."""
    l_mid = 0.5 + 0.01 * K
    l_mid[M["BFSH"]] = l_bfsh
    row = _modules(l_mid=l_mid)[ROW["M2_knee_overextension"]]
    vas = -p(15) * (l_bfsh - p(14)) if l_bfsh > p(14) else 0.0  # p14 = 1.85 l_opt: rarely active (§8.11)
    _only(row, {"HAM": p(13) * 500.25, "VAS": vas, "BFSH": p(17) * (l_bfsh - p(16)), "GAS": p(18) * 900.75})
    if l_bfsh == 2.0:
        assert row[M["VAS"]] == pytest.approx(-0.082456492647579 * 0.154251433598725, rel=1e-12)
    else:
        assert row[M["VAS"]] == 0.0


@pytest.mark.parametrize("theta, omega", [(0.2, 0.3), (0.0, -0.5)])
def test_m3_trunk_balance(theta, omega):
    """e = θ − θ_ref (θ_ref = −p41 = 0.127748 rad forward): S_HFL += [−p19 e − p20 ω]^+,
    g = p21 e + p22 ω, S_GLU += [g]^+, S_HAM += [p23 g]^+."""
    row = _modules(theta=theta, omega=omega)[ROW["M3_trunk_balance"]]
    e = theta - 0.127747894780279
    hfl = max(-0.159928337005625 * e - 0.130386389789699 * omega, 0.0)
    g = 0.486184074319788 * e + 0.128572131321746 * omega
    _only(row, {"HFL": hfl, "GLU": max(g, 0.0), "HAM": max(1.296062721553886 * g, 0.0)})
    if theta == 0.2:  # leaning forward of the reference: hip extensors only
        assert row[M["HFL"]] == 0.0 and row[M["GLU"]] == pytest.approx(0.0736995, rel=1e-5)
    else:  # upright and pitching backward: hip flexor only
        assert row[M["GLU"]] == 0.0 and row[M["HFL"]] == pytest.approx(0.0856237, rel=1e-5)


def test_m4_swing_leg_interaction_uses_the_contralateral_swing_stimulation():
    """S_HFL += p36 S_sw,c[GLU] + p37 S_sw,c[HAM]; m = p38 S_sw,c[HFL] + p39 S_sw,c[RF];
    S_GLU += m; S_HAM += p40 m (no positive parts, no delay)."""
    S = 0.02 * (K + 1)  # HFL 0.06, GLU 0.08, HAM 0.10, RF 0.12
    row = _modules(S_sw_c=S)[ROW["M4_swing_compensation"]]
    m = 0.019844772128168 * 0.06 + 0.057719336660499 * 0.12
    _only(row, {"HFL": 0.044768140516679 * 0.08 + 0.012115370232484 * 0.10, "GLU": m, "HAM": 1.303837761265876 * m})
    # the module reads nothing but the contralateral swing stimulation
    assert np.all(_modules(S_sw_c=np.zeros(11))[ROW["M4_swing_compensation"]] == 0.0)


def test_m5_ankle_flexion():
    """S_TA += p25 [l_TA − p24]^+ − p26 F_SOL (TA length and SOL force 10 ms; p25 < 0)."""
    row = _modules()[ROW["M5_ankle_flexion"]]
    l_ta = 0.6 + 0.1  # l_long[TA]
    _only(row, {"TA": -0.136101612968966 * (l_ta - 0.144232954682183) - 0.00023920406453 * 1000.75})
    short = 0.1 * np.ones(11)  # TA shorter than p24: only the SOL inhibition remains
    _only(_modules(l_long=short)[ROW["M5_ankle_flexion"]], {"TA": -p(26) * 1000.75})


@pytest.mark.parametrize("theta_lat, omega_lat", [(-0.05, -0.1), (0.04, 0.2)])
def test_coronal_hip_abductor_adductor_control(theta_lat, omega_lat):
    """S_HAB += p29 F_HAB + [−p30 θ_lat − p31 ω_lat]^+ + p34 S_sw,c[HAB];
    S_HAD += [p32 θ_lat + p33 ω_lat]^+ + p35 S_sw,c[HAD]."""
    row = _modules(theta_lat=theta_lat, omega_lat=omega_lat)[ROW["coronal"]]
    roll_hab = max(-3.562773360693282 * theta_lat - 0.627534849109971 * omega_lat, 0.0)
    roll_had = max(0.357091904724399 * theta_lat + 0.113432802906987 * omega_lat, 0.0)
    _only(row, {"HAB": 7.3220761435e-05 * 100.25 + roll_hab + 1.295007406594453 * 0.02,
                "HAD": roll_had + 0.006093266691444 * 0.04})
    assert (roll_hab > 0) == (theta_lat < 0)  # trunk rolls away from the stance leg -> abductors


def test_rf_gets_only_its_basis_and_the_sum_is_clipped():
    x = _inputs(theta=0.3, omega=1.0)
    x["F_short"] = x["F_short"].copy()
    x["F_short"][M["GLU"]] = 1e5  # M1 GLU ≈ 28 -> clipped to 1
    args = (x["F_short"], x["F_mid"], x["F_long"], x["l_mid"], x["l_long"], x["theta"], x["omega"],
            x["theta_lat"], x["omega_lat"], x["S_sw_c"], P)
    rows = stance_modules(*args)
    assert np.all(rows[1:, M["RF"]] == 0.0) and rows[0, M["RF"]] == p(4)
    total = rows.sum(axis=0)
    S = stance_stimulation(*args)
    np.testing.assert_allclose(S, np.clip(total, 0.01, 1.0), rtol=1e-15)
    assert S[M["GLU"]] == 1.0 and total[M["GLU"]] > 1
    assert S[M["TA"]] == 0.01 and total[M["TA"]] < 0.01  # M5 suppresses TA to the floor (§8.10)
    assert S[M["RF"]] == 0.01  # p4 = 1.6e-4 lies below the floor


def _stance_block_context(leg="left", **over):
    blk = StanceReflexes(leg)
    ctx = blk.CreateDefaultContext()
    x = _inputs(**over)
    for port, key in (("force_short", "F_short"), ("force_mid", "F_mid"), ("force_long", "F_long"),
                      ("length_mid", "l_mid"), ("length_long", "l_long"), ("trunk_pitch", "theta"),
                      ("trunk_pitch_rate", "omega"), ("trunk_roll", "theta_lat"), ("trunk_roll_rate", "omega_lat"),
                      ("contralateral_swing_stimulation", "S_sw_c")):
        blk.GetInputPort(port).FixValue(ctx, np.atleast_1d(x[key]))
    return blk, ctx, x


def test_stance_block_evaluates_the_kernel_and_is_direct_feedthrough():
    blk, ctx, x = _stance_block_context(theta=0.1, omega=-0.2, theta_lat=0.03, omega_lat=0.1)
    args = (x["F_short"], x["F_mid"], x["F_long"], x["l_mid"], x["l_long"], x["theta"], x["omega"],
            x["theta_lat"], x["omega_lat"], x["S_sw_c"], P)
    np.testing.assert_array_equal(blk.GetOutputPort("stimulation").Eval(ctx), stance_stimulation(*args))
    np.testing.assert_array_equal(blk.modules(ctx), stance_modules(*args))
    ft = _feedthrough(blk)
    assert len(ft) == 10 and all(ft.values())
    assert blk.num_discrete_state_groups() == 0 and blk.num_continuous_states() == 0


# --------------------------------------------------------------------------------------
# stance delays and wiring (§4.1)
# --------------------------------------------------------------------------------------
def test_stance_delay_look_back_and_its_limit():
    assert [stance_delay_steps(d, 1e-3) for d in (0.0025, 0.005, 0.010, 0.0175)] == [1, 3, 8, 16]
    assert [stance_delay_steps(d, 5e-4) for d in (0.0025, 0.005, 0.010, 0.0175)] == [3, 8, 18, 33]
    assert stance_delay_steps(0.0025, 2e-3) == 0  # 2.5 ms at a 2-ms period: the sample of t_k - 4 ms
    with pytest.raises(ValueError, match="must exceed the neural period"):
        stance_delay_steps(0.0025, 2.5e-3)


class _HeldRamp(LeafSystem):
    """A discrete source like the muscles: every ``h`` it takes the value offset + slope·t and holds it."""

    def __init__(self, offset, slope, h):
        super().__init__()
        self._o, self._s = np.asarray(offset, float), np.asarray(slope, float)
        xd = self.DeclareDiscreteState(len(self._o))
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, lambda c, d: d.set_value(self._o + self._s * c.get_time()))
        self.DeclareStateOutputPort("y", xd)


def _stance_diagram(leg, sources, h):
    b = DiagramBuilder()
    ports = {k: b.AddSystem(s).get_output_port() for k, s in sources.items()}
    blk = add_stance_reflexes(b, leg, h, **ports)
    logs = {"delayed": LogVectorOutput(blk.GetOutputPort("delayed_signals"), b, h),
            "stimulation": LogVectorOutput(blk.GetOutputPort("stimulation"), b, h)}
    return b.Build(), blk, logs


def _sources(kind, h):
    rng = np.random.default_rng(3)
    base = {"muscle_force": rng.uniform(0, 3000, N_MUSCLES), "fiber_length": rng.uniform(0.03, 0.15, N_MUSCLES),
            "body_sensors": rng.uniform(-0.3, 0.3, 13), "swing_stimulation": rng.uniform(0.001, 1, N_MUSCLES)}
    if kind == "constant":
        return base, {k: ConstantVectorSource(v) for k, v in base.items()}
    return base, {k: _HeldRamp(v, np.full(len(v), 1.0), h) for k, v in base.items()}


@pytest.mark.parametrize("leg", ["left", "right"])
def test_stance_block_selects_leg_signs_and_contralateral_swing(leg):
    h = 1e-3
    base, sources = _sources("constant", h)
    diagram, blk, logs = _stance_diagram(leg, sources, h)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.03)
    sl = slice(0, 11) if leg == "left" else slice(11, 22)
    sc = slice(11, 22) if leg == "left" else slice(0, 11)
    s = -1.0 if leg == "left" else 1.0
    b = base["body_sensors"]
    lnorm = base["fiber_length"][sl] / muscle_constants().l_opt[sl]
    expected = stance_stimulation(base["muscle_force"][sl], base["muscle_force"][sl], base["muscle_force"][sl],
                                  lnorm, lnorm, -b[9], -b[11], s * b[10], s * b[12], base["swing_stimulation"][sc], P)
    ctx = sim.get_context()
    bc = blk.GetMyContextFromRoot(ctx)
    np.testing.assert_allclose(blk.GetOutputPort("stimulation").Eval(bc), expected, rtol=1e-12)
    np.testing.assert_allclose(blk.modules(bc).sum(axis=0).clip(0.01, 1.0), expected, rtol=1e-12)
    # before a delay has elapsed its signal is 0 (the Transport Delay's initial output, §4.1)
    log = logs["delayed"].FindLog(ctx)
    t, y = log.sample_times(), log.data()[55]  # θ = −TrunkRot_sag, 17.5 ms
    assert np.all(y[t < 0.0175 - 1e-9] == 0.0) and np.all(y[t > 0.0175 + 1e-9] == -b[9])
    ft = _feedthrough(blk)
    assert ft[("swing_stimulation", "stimulation")] and sum(ft.values()) == 1


@pytest.mark.parametrize("h", [1e-3, 5e-4])
def test_stance_delays_deliver_the_held_source_at_t_minus_delay(h):
    """Ramp test: a logger samples like a block update, so what it reads at t_k is what the
    muscles read: each source (a held ramp of the same period, like the muscles and the
    vestibular filters) as held at t_k − Δ -- 2.5 / 5 / 10 ms forces, 5 / 10 ms lengths,
    17.5 ms trunk angles, 2.5 ms trunk rates -- and 0 while t_k < Δ."""
    base, sources = _sources("ramp", h)
    diagram, blk, logs = _stance_diagram("right", sources, h)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.03)
    ctx = sim.get_context()
    lopt = muscle_constants().l_opt[11:]
    b = base["body_sensors"]
    cases = {  # name: (rows of delayed_signals, delay, offset, slope)
        "force_short": (slice(0, 11), 0.0025, base["muscle_force"][11:], 1.0),
        "force_mid": (slice(11, 22), 0.005, base["muscle_force"][11:], 1.0),
        "force_long": (slice(22, 33), 0.01, base["muscle_force"][11:], 1.0),
        "length_mid": (slice(33, 44), 0.005, base["fiber_length"][11:] / lopt, 1.0 / lopt),
        "length_long": (slice(44, 55), 0.01, base["fiber_length"][11:] / lopt, 1.0 / lopt),
        "trunk_pitch": (slice(55, 56), 0.0175, -b[9:10], -1.0), "trunk_pitch_rate": (slice(56, 57), 0.0025, -b[11:12], -1.0),
        "trunk_roll": (slice(57, 58), 0.0175, b[10:11], 1.0), "trunk_roll_rate": (slice(58, 59), 0.0025, b[12:13], 1.0),
    }
    log = logs["delayed"].FindLog(ctx)
    t, y = log.sample_times(), log.data()
    for name, (rows, delay, offset, slope) in cases.items():
        late = t >= delay - 1e-12
        held = h * np.floor((t[late] - delay) / h + 1e-9)  # the last source update at or before t_k − Δ
        expect = offset[:, None] + np.outer(np.broadcast_to(slope, offset.shape), held)
        np.testing.assert_allclose(y[rows][:, late], expect, atol=1e-12, err_msg=name)
        assert np.all(y[rows][:, ~late] == 0.0), name


# --------------------------------------------------------------------------------------
# leg selection, §5
# --------------------------------------------------------------------------------------
def test_leg_selector_routing_and_feedthrough():
    sel = LegSelector()
    ctx = sel.CreateDefaultContext()
    st_l, st_r, sw = np.full(11, 0.1), np.full(11, 0.2), np.arange(22) / 100.0
    sel.GetInputPort("stance_stimulation_left").FixValue(ctx, st_l)
    sel.GetInputPort("stance_stimulation_right").FixValue(ctx, st_r)
    sel.GetInputPort("swing_stimulation").FixValue(ctx, sw)
    sel.GetInputPort("left_stance").FixValue(ctx, [1.0])
    np.testing.assert_array_equal(sel.GetOutputPort("stimulation").Eval(ctx), np.concatenate([st_l, sw[11:]]))
    sel.GetInputPort("left_stance").FixValue(ctx, [0.0])
    np.testing.assert_array_equal(sel.GetOutputPort("stimulation").Eval(ctx), np.concatenate([sw[:11], st_r]))
    # double-support window: the trailing (swing) leg keeps its stance stimulation too
    sel.GetInputPort("trailing_stance").FixValue(ctx, [1.0])
    np.testing.assert_array_equal(sel.GetOutputPort("stimulation").Eval(ctx), np.concatenate([st_l, st_r]))
    sel.GetInputPort("trailing_stance").FixValue(ctx, [0.0])
    np.testing.assert_array_equal(sel.GetOutputPort("stimulation").Eval(ctx), np.concatenate([sw[:11], st_r]))
    assert all(_feedthrough(sel).values()) and len(_feedthrough(sel)) == 5


# --------------------------------------------------------------------------------------
# gait state machine, §6.1
# --------------------------------------------------------------------------------------
def _run_fsm(contact_fn, t_end, h=H, sensors_fn=None, **kwargs):
    """Step the FSM by hand (as the simulator would) and return the state sampled
    before each update, the transition times and the sampled outputs (``sensors_fn(t)``: the
    13 body sensors of the XcoM step timing)."""
    fsm = GaitStateMachine(h, **kwargs)
    ctx = fsm.CreateDefaultContext()
    rows, transitions = [], []
    for k in range(int(round(t_end / h)) + 1):
        t = k * h
        ctx.SetTime(t)
        fsm.GetInputPort("contact").FixValue(ctx, contact_fn(t))
        if sensors_fn is not None:
            fsm.GetInputPort("body_sensors").FixValue(ctx, sensors_fn(t))
        out = {name: fsm.GetOutputPort(name).Eval(ctx).copy()
               for name in ("phase", "left_stance", "early", "swing_mask", "state", "trailing_stance")}
        rows.append((t, out))
        before = int(out["state"][0])
        ctx.get_mutable_discrete_state().SetFrom(fsm.EvalUniquePeriodicDiscreteUpdate(ctx))
        after = int(fsm.GetOutputPort("state").Eval(ctx)[0])
        if after != before:
            transitions.append((t, before, after))
    return fsm, rows, transitions


def test_fsm_starts_in_early_right_swing_with_left_stance():
    fsm, rows, _ = _run_fsm(lambda t: [1.0, 0.0], 0.0)
    out = rows[0][1]
    assert out["state"][0] == 0 and out["left_stance"][0] == 1 and out["early"][0] == 1
    np.testing.assert_array_equal(out["phase"], [0.0, 0.3])
    np.testing.assert_array_equal(out["swing_mask"], [0, 0, 0, 0, 1, 1, 1, 1])


def test_fsm_transitions_from_scripted_contacts():
    """Early swing lasts 0.3 s; late swing until the swing foot touches down; contact in
    early swing is ignored; a foot already down ends late swing at the next update."""
    def contact(t):
        right = (0.1 <= t < 0.2) or t >= 0.42  # a blip during early right swing, then heel strike at 0.42 s
        left = not (0.45 <= t < 0.6)  # left foot lifts during its early swing, is down again before late swing
        return [float(left), float(right)]

    _, rows, tr = _run_fsm(contact, 1.5)
    times = [t for t, *_ in tr]
    states = [(a, b) for _, a, b in tr]
    assert states[:5] == [(0, 1), (1, 2), (2, 3), (3, 0), (0, 1)]
    np.testing.assert_allclose(times[0], 0.3, atol=1e-12)  # not at the 0.1 s blip
    np.testing.assert_allclose(times[1], 0.42, atol=1e-12)  # right heel strike
    np.testing.assert_allclose(times[2], 0.72, atol=1e-12)  # 0.3 s after
    np.testing.assert_allclose(times[3], 0.72 + H, atol=1e-12)  # left foot already down: next update
    np.testing.assert_allclose(times[4], 0.72 + H + 0.3, atol=1e-12)
    np.testing.assert_allclose(times[5], 0.72 + 2 * H + 0.3, atol=1e-12)  # right still down
    # outputs per state, sampled after each transition
    by_time = dict(rows)
    for t, _, s in tr[:4]:
        out = by_time[min(by_time, key=lambda u: abs(u - (t + H)))]
        assert out["state"][0] == s
        assert out["left_stance"][0] == float(s in (0, 1)) and out["early"][0] == float(s in (0, 2))
        swing = slice(4, 8) if s in (0, 1) else slice(0, 4)
        assert np.all(out["swing_mask"][swing] == 1) and out["swing_mask"].sum() == 4
        assert out["phase"][1] == (0.3 if s in (0, 2) else 0.2)
    # the phase id changes at every EarlyLate edge and only there
    ids = np.array([out["phase"][0] for _, out in rows])
    assert np.count_nonzero(np.diff(ids)) == len(tr) and np.all(np.diff(ids) >= 0)


def test_fsm_step_duration_scales_early_swing_and_the_plan_phases():
    """StepDur 0.6 s instead of 0.5 s: early swing 0.36 s, planner phases 0.36 / 0.24 s."""
    _, rows, tr = _run_fsm(lambda t: [1.0, float(t >= 0.5)], 0.6, step_duration=0.6)
    np.testing.assert_allclose(tr[0][0], 0.36, atol=1e-12)
    assert tr[0][1:] == (0, 1) and tr[1][1:] == (1, 2)
    np.testing.assert_allclose(tr[1][0], 0.5, atol=1e-12)
    by_time = dict(rows)
    assert by_time[0.0]["phase"][1] == pytest.approx(0.36) and by_time[0.4]["phase"][1] == pytest.approx(0.24)
    with pytest.raises(ValueError, match="step_duration = 0.1 s is out of range"):
        GaitStateMachine(H, step_duration=0.1)


def test_fsm_double_support_window_follows_each_heel_strike():
    """double_support 0.05 s: trailing_stance is 1 for 0.05 s after each late -> early
    transition (heel strike), 0 otherwise, and always 0 as built."""
    def contact(t):
        return [1.0, float(t >= 0.42)]

    _, rows, tr = _run_fsm(contact, 0.6, h=1e-3, double_support=0.05)
    flag = {round(t, 6): out["trailing_stance"][0] for t, out in rows}
    hs = tr[1][0]  # 1 -> 2 at the right heel strike
    assert tr[1][1:] == (1, 2) and hs == pytest.approx(0.42)
    # sampled before each update: on from the update after the strike until 0.05 s after it
    on = [t for t, v in flag.items() if v > 0.5]
    assert min(on) == pytest.approx(hs + 1e-3) and max(on) == pytest.approx(hs + 0.05)
    assert all(v == 0.0 for t, v in flag.items() if t <= hs)  # early swing at the start is not a heel strike
    _, rows, _ = _run_fsm(contact, 0.6, h=1e-3)
    assert all(out["trailing_stance"][0] == 0.0 for _, out in rows)
    with pytest.raises(ValueError, match="double_support = 0.4 s is out of range"):
        GaitStateMachine(H, double_support=0.4)


def test_fsm_outputs_are_state_outputs():
    fsm = GaitStateMachine(H)
    assert not any(_feedthrough(fsm).values()) and len(_feedthrough(fsm)) == 6
    ctx = fsm.CreateDefaultContext()
    ctx.SetTime(1.0)
    fsm.set_state(ctx, 3, time_in_state=0.05)
    assert fsm.time_in_state(ctx) == pytest.approx(0.05)
    assert fsm.GetOutputPort("left_stance").Eval(ctx)[0] == 0 and fsm.GetOutputPort("early").Eval(ctx)[0] == 0


# --------------------------------------------------------------------------------------
# balance control, §6.2–6.3
# --------------------------------------------------------------------------------------
def test_balance_law_reproduces_the_recorded_initial_targets():
    """init_angle_sag = 2.24794, init_angle_lat = −0.074442 follow exactly from
    init_sensor_body, p42..p45, p50 with the left leg in stance in early swing."""
    s0 = mat_file("init_sensor_body")
    u_sag, u_lat = balance_filter_inputs(s0, True, True, P)
    assert u_sag == pytest.approx(mat_file("init_angle_sag")[0], abs=1e-14)
    assert u_lat == pytest.approx(mat_file("init_angle_lat")[0], abs=1e-14)
    # by hand: φ = p50 + p43 v_x − p42 d_L,x ; θ_HP = π − φ + TrunkRot_sag
    phi = 0.4372 + 0.173853178764041 * 1.2994029520706585 + 0.470750800780965 * 0.12861463006418006
    assert u_sag == pytest.approx(math.pi - phi - 0.17000001070158371, abs=1e-14)
    assert u_sag == pytest.approx(2.2479418690804867, abs=1e-14)
    bc = BalanceControl(H)
    x0 = bc.CreateDefaultContext().get_discrete_state_vector().CopyToVector()
    np.testing.assert_array_equal(x0, [mat_file("init_angle_sag")[0], mat_file("init_angle_lat")[0]])


def test_balance_late_gains_and_right_stance_use_the_right_ankle():
    s = np.array([0.1, 1.2, 0.05, -0.2, 1.1, -0.12, 1.3, 0.0, 0.1, -0.15, 0.02, 0.0, 0.0])
    u_sag, u_lat = balance_filter_inputs(s, False, False, P)
    phi = -0.2062 + 0.196032366729759 * 1.3 + 0.298492561015485 * 0.2  # late: p52, p47, p46; d_R,x = −0.2
    phi_lat = 0.343119300552458 * 0.1 + 0.015519778212749 * 0.12  # p49, p48; d_R,z = −0.12
    assert u_sag == pytest.approx(math.pi - phi - 0.15, abs=1e-14)
    assert u_lat == pytest.approx(phi_lat + 0.02, abs=1e-14)


def _balance(left_stance, early, sensors):
    bc = BalanceControl(H)
    ctx = bc.CreateDefaultContext()
    bc.GetInputPort("body_sensors").FixValue(ctx, sensors)
    bc.GetInputPort("left_stance").FixValue(ctx, [float(left_stance)])
    bc.GetInputPort("early").FixValue(ctx, [float(early)])
    return bc, ctx


def test_balance_target_lpf_is_the_exact_discretisation():
    s = mat_file("init_sensor_body").copy()
    s[6] += 0.5  # faster than at t = 0: the hip-pitch target must flex
    bc, ctx = _balance(True, True, s)
    x0 = ctx.get_discrete_state_vector().CopyToVector()
    u = np.array(balance_filter_inputs(s, True, True, P))
    a = math.exp(-H / 0.1)
    for k in range(1, 201):
        ctx.get_mutable_discrete_state().SetFrom(bc.EvalUniquePeriodicDiscreteUpdate(ctx))
        if k == 1:
            np.testing.assert_allclose(ctx.get_discrete_state_vector().CopyToVector(), a * x0 + (1 - a) * u, rtol=1e-15)
    # step response of 1/(0.1 s + 1) sampled at t = 0.1 s: u + (x0 − u) e^{−1}
    np.testing.assert_allclose(ctx.get_discrete_state_vector().CopyToVector(), u + (x0 - u) * math.exp(-1.0), rtol=1e-12)
    assert u[0] < x0[0] and u[0] - x0[0] == pytest.approx(-0.173853178764041 * 0.5, rel=1e-12)


def test_balance_targets_for_each_swing_leg_and_phase():
    s = mat_file("init_sensor_body")
    xs, xl = 2.3, -0.07
    for left_stance, early in [(True, True), (True, False), (False, True), (False, False)]:
        bc, ctx = _balance(left_stance, early, s)
        ctx.SetDiscreteState([xs, xl])
        tgt = bc.GetOutputPort("target").Eval(ctx)
        ang, vel, acc = tgt[:8], tgt[8:16], tgt[16:]
        sw = slice(4, 8) if left_stance else slice(0, 4)
        st = slice(0, 4) if left_stance else slice(4, 8)
        knee = 2.0394 if early else 3.1154  # p51 / p53
        roll = xl if left_stance else -xl  # negated for the LEFT swing leg, after the LPF
        np.testing.assert_array_equal(ang[sw], [xs, roll, knee, 1.4])
        np.testing.assert_array_equal(vel[sw], [0, 0, 0, 20.0])
        np.testing.assert_array_equal(acc[sw], [0, 0, 0, 20.0 if early else 100.0])
        assert np.all(ang[st] == 0) and np.all(vel[st] == 0) and np.all(acc[st] == 0)


def test_balance_feedthrough():
    ft = _feedthrough(BalanceControl(H))
    assert ft == {("body_sensors", "target"): False, ("left_stance", "target"): True, ("early", "target"): True}


# --------------------------------------------------------------------------------------
# vestibular and contact sensors on the walking initial state, §2.7, §2.9, §2.10
# --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def walker_sensors():
    b = DiagramBuilder()
    body = add_body(b, time_step=1e-3, contact_approximation="sap")
    vest = add_vestibular(b, body, H)
    vest_settled = add_vestibular(b, body, H, rate_filter_start="settled", name="vestibular_settled")
    contact = b.AddSystem(ContactSensor(body))
    b.Connect(body.plant.get_state_output_port(), contact.state_port)
    diagram = b.Build()
    ctx = diagram.CreateDefaultContext()
    pc = body.plant.GetMyMutableContextFromRoot(ctx)
    body.plant.get_applied_generalized_force_input_port().FixValue(pc, np.zeros(body.plant.num_velocities()))
    R = (RotationMatrix.MakeYRotation(IC["qY0"]) @ RotationMatrix.MakeZRotation(IC["qP0"])
         @ RotationMatrix.MakeXRotation(IC["qR0"]))
    body.set_joint_state(pc, initial_joint_angles(), np.zeros(8))
    body.set_trunk_state(pc, IC["position_m"], R, IC["velocity_m_s"], IC["angular_velocity_world_rad_s"])
    return body, diagram, ctx, pc, vest, vest_settled, contact


def test_vestibular_reproduces_the_recorded_initial_sensors(walker_sensors):
    body, diagram, ctx, pc, vest, *_ = walker_sensors
    vc = vest.vestibular.GetMyContextFromRoot(ctx)
    raw_body = vest.vestibular.GetOutputPort("body_sensors_raw").Eval(vc)
    raw_world = vest.vestibular.GetOutputPort("world_sensors_raw").Eval(vc)
    np.testing.assert_allclose(raw_body, mat_file("init_sensor_body")[:11], atol=1e-9)
    np.testing.assert_allclose(raw_world, mat_file("init_sensor_world"), atol=1e-9)
    np.testing.assert_array_equal(vest.vestibular.GetOutputPort("trunk_pitch_roll_raw").Eval(vc), raw_body[9:11])
    np.testing.assert_array_equal(vest.vestibular.GetOutputPort("raw_sensors").Eval(vc), np.concatenate([raw_body, raw_world]))
    # the filtered outputs start at the recorded filter ICs
    np.testing.assert_array_equal(vest.body_sensors.Eval(vest.body_filter.GetMyContextFromRoot(ctx)), mat_file("init_sensor_body"))
    np.testing.assert_array_equal(vest.world_sensors.Eval(vest.world_filter.GetMyContextFromRoot(ctx)), mat_file("init_sensor_world"))


@pytest.mark.parametrize("start", ["as_built", "settled"])
def test_vestibular_rates_are_der_then_lpf_of_the_raw_angles(walker_sensors, start):
    """One filter update: LPF_0.01 of [raw 11, DER_0.015(raw angles)]; as built the DER
    starts at zero state, so the first rate input is TrunkRot/0.015 (≈ −11 rad/s pitch)."""
    body, diagram, ctx, pc, vest, vest_settled, _ = walker_sensors
    v = vest if start == "as_built" else vest_settled
    vc = v.vestibular.GetMyContextFromRoot(ctx)
    raw_body = v.vestibular.GetOutputPort("body_sensors_raw").Eval(vc)
    fc = v.body_filter.GetMyContextFromRoot(ctx)
    nxt = v.body_filter.EvalUniquePeriodicDiscreteUpdate(fc).get_vector().CopyToVector()
    x0 = mat_file("init_sensor_body")
    der_state = np.zeros(2) if start == "as_built" else x0[9:11]
    u = np.concatenate([raw_body, (raw_body[9:11] - der_state) / 0.015])
    a = math.exp(-H / 0.01)
    np.testing.assert_allclose(nxt, a * x0 + (1 - a) * u, rtol=1e-12, atol=1e-15)
    if start == "as_built":
        assert u[11] == pytest.approx(-0.17 / 0.015, rel=1e-6)
    else:
        assert abs(u[11]) < 1e-9


def test_vestibular_feedthrough_and_floating_only(walker_sensors):
    body, *_, vest, _, _ = walker_sensors
    ft = _feedthrough(vest.vestibular)
    assert len(ft) == 4 and all(ft.values())
    # the filtered outputs are filter states: nothing feeds through add_vestibular's banks
    assert not any(_feedthrough(vest.body_filter).values()) and not any(_feedthrough(vest.world_filter).values())
    fixed_builder = DiagramBuilder()
    fixed = add_body(fixed_builder, fixed_trunk=True)
    with pytest.raises(ValueError, match="floating"):
        Vestibular(fixed)


def test_contact_sensor_flags_from_sphere_heights(walker_sensors):
    body, diagram, ctx, pc, *_, contact = walker_sensors
    cc = contact.GetMyContextFromRoot(ctx)
    np.testing.assert_array_equal(contact.GetOutputPort("contact").Eval(cc), [1.0, 0.0])  # left flat foot down, §2.9
    x = body.plant.GetPositionsAndVelocities(pc)
    h = contact.sphere_heights(x)
    np.testing.assert_allclose(h, body.contact_point_positions(pc)[:, :, 1], atol=1e-15)
    # threshold: the lowest left sphere 0.1 µm above / below its radius (separation ±0.1 µm)
    r = contact.radius
    for dy, flag in ((r - h[0].min() + 1e-7, 0.0), (r - h[0].min() - 1e-7, 1.0)):
        xs = x.copy()
        pose = body.plant.GetFreeBodyPose(pc, body.trunk)
        ctx2 = body.plant.CreateDefaultContext()
        body.plant.SetPositionsAndVelocities(ctx2, x)
        body.plant.SetFreeBodyPose(ctx2, body.trunk, type(pose)(pose.rotation(), pose.translation() + [0, 0, dy]))
        xs = body.plant.GetPositionsAndVelocities(ctx2)
        assert contact.flags(xs)[0] == flag
    # the plant's own contact results agree at the initial state: only left-foot spheres touch
    results = body.plant.get_contact_results_output_port().Eval(pc)
    ids = {results.point_pair_contact_info(i).point_pair().id_A for i in range(results.num_point_pair_contacts())}
    ids |= {results.point_pair_contact_info(i).point_pair().id_B for i in range(results.num_point_pair_contacts())}
    assert ids & set(body.contact_geometries["left"]) and not ids & set(body.contact_geometries["right"])
    assert len(ids & set(body.contact_geometries["left"])) == int((h[0] < r).sum())
    assert all(_feedthrough(contact).values()) and len(_feedthrough(contact)) == 1


def test_compiled_kinematics_equal_drakes_on_random_states(walker_sensors):
    """The vestibular and contact blocks use walker.body.kinematics.chain_kinematics instead of a
    private plant context: same poses as Drake (to rounding), for random states including a
    non-unit quaternion (Drake normalises it; so must the kernel)."""
    from walker.body.kinematics import chain_kinematics

    body, diagram, ctx, pc, vest, _, contact = walker_sensors
    c = body.chain_constants()
    rng = np.random.default_rng(7)
    nq, nv = body.plant.num_positions(), body.plant.num_velocities()
    ctx2 = body.plant.CreateDefaultContext()
    frames = [body.trunk.body_frame()] + [jt.child_body().body_frame() for jt in body.joints]
    for _ in range(5):
        x = rng.normal(size=nq + nv)
        x[c[0]:c[0] + 4] *= 1.7
        body.plant.SetPositionsAndVelocities(ctx2, x)
        R, p, v, w = chain_kinematics(x, *c)
        for k, f in enumerate(frames):
            X = f.CalcPoseInWorld(ctx2)
            np.testing.assert_allclose(R[k], X.rotation().matrix(), atol=1e-14)
            np.testing.assert_allclose(p[k], X.translation(), atol=1e-14)
        V = body.trunk.EvalSpatialVelocityInWorld(ctx2)
        np.testing.assert_allclose(v, V.translational(), atol=1e-15)
        np.testing.assert_allclose(w, V.rotational(), atol=1e-15)
        np.testing.assert_allclose(vest.vestibular.sensors(x), vest.vestibular.sensors_drake(x), atol=1e-12)
        np.testing.assert_allclose(contact.sphere_heights(x), contact.sphere_heights_drake(x), atol=1e-14)


def test_fsm_xcom_step_timing_ends_early_swing_sooner_once_the_xcom_leaves_its_band():
    """walker.supraspinal.step_timing on scripted sensors (StepDur 0.5 s: early swing 0.3 s; T_min 0.2 s,
    band [−0.03, 0.2] m): ξ = d_L,z + v_z/ω0 (left stance), −(d_R,z + v_z/ω0) (right stance)."""
    from walker.sensors.layout import D_LEFT, D_RIGHT, V_HEADING
    from walker.supraspinal.step_timing import OMEGA0, xcom_inward

    def sensors(dl_z=0.05, dr_z=-0.05, v_z=0.0):
        x = np.zeros(13)
        x[D_LEFT + 2], x[D_RIGHT + 2], x[V_HEADING + 2] = dl_z, dr_z, v_z
        return x

    assert xcom_inward(sensors(0.05, v_z=-0.5), True) == pytest.approx(0.05 - 0.5 / OMEGA0)
    assert xcom_inward(sensors(dr_z=-0.05, v_z=-0.5), False) == pytest.approx(0.05 + 0.5 / OMEGA0)
    contact = lambda t: [1.0, float(t >= 0.45)]  # noqa: E731  right heel strike at 0.45 s
    on = dict(timing_min=0.2, xcom_band=(-0.03, 0.2))
    # inside the band: as built (0.3 s)
    _, _, tr = _run_fsm(contact, 0.5, sensors_fn=lambda t: sensors(), **on)
    assert tr[0][1:] == (0, 1) and tr[0][0] == pytest.approx(0.3)
    # pushed to the left at 0.1 s: v_z = −0.5 m/s, ξ = 0.05 − 0.16 < −0.03 -> ends at T_min
    _, _, tr = _run_fsm(contact, 0.5, sensors_fn=lambda t: sensors(v_z=-0.5 if t >= 0.1 else 0.0), **on)
    assert tr[0][0] == pytest.approx(0.2)
    # ... and after T_min at the first update with ξ outside the band
    _, _, tr = _run_fsm(contact, 0.5, sensors_fn=lambda t: sensors(v_z=-0.5 if t >= 0.25 else 0.0), **on)
    assert tr[0][0] == pytest.approx(0.25)
    # right stance (state 2 after the heel strike at 0.45 s): d_R,z = −0.3 m, ξ = 0.3 > 0.2 -> 0.2 s after it
    _, _, tr = _run_fsm(contact, 0.8, sensors_fn=lambda t: sensors(dr_z=-0.3), **on)
    assert tr[1][1:] == (1, 2) and tr[2][1:] == (2, 3) and tr[2][0] - tr[1][0] == pytest.approx(0.2)
    # as built: no sensor input, the timing is that of test_fsm_transitions_from_scripted_contacts
    assert not GaitStateMachine(H).HasInputPort("body_sensors")
    with pytest.raises(ValueError, match="step timing minimum"):
        GaitStateMachine(H, timing_min=0.3)
