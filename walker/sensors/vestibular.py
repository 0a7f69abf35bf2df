"""The "Vestibular System" of MODEL_SPEC §2.10: formulas, compiled kernel and Drake blocks.

* pure functions of the §2.10 formulas (:func:`heading_frame`, :func:`com_to_ankle`,
  :func:`trunk_pitch_roll`, :func:`euler_xyz_intrinsic`, :func:`body_frame_sensors`);
* their compiled scalar form :func:`raw_sensors` and :func:`vestibular_kernel` (with the
  compiled chain of :mod:`walker.body.kinematics`), what the block calls every period;
* :class:`Vestibular` / :func:`add_vestibular` -- the block and its LPF_0.01 / DER_0.015
  filter banks (exact discretisations of :mod:`walker.sensors.filters`).

The vectors' slots are named once in :mod:`walker.sensors.layout`. All positions and
velocities are in the MODEL world (y up, x forward, z right; §2.1), metres and m/s; angles
in rad.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem, OutputPort, ValueProducer
from pydrake.systems.primitives import MatrixGain, Multiplexer

from ..body.kinematics import FOOT_ROWS, THIGH_ROWS, chain_kinematics, mat3_into, mat_vec
from ..body.plant import R_WM, Body
from ..model.params import LEGS, mat_file, raw
from .filters import filtered_derivative, low_pass_filter
from .layout import D_LEFT, D_RIGHT, N_BODY, N_BODY_RAW, N_WORLD, TRUNK_ROT_LAT, TRUNK_ROT_SAG, V_HEADING

_FILTERS = raw()["control"]["first_order_filters"]

_Y = np.array([0.0, 1.0, 0.0])


def _sgn(x: float) -> float:
    """Sign with sgn(0) = +1 (MODEL_SPEC §2.10)."""
    return 1.0 if x >= 0.0 else -1.0


def heading_frame(p_HL, p_HR) -> np.ndarray:
    r"""Heading-frame rotation ``R_h`` (3×3) from the hip positions (MODEL_SPEC §2.10).

    .. math::
        z_h = \frac{[1,0,1]\odot(p_{HR}-p_{HL})}{\lVert\cdot\rVert},\quad y = [0,1,0],\quad
        x_h = y \times z_h,\qquad R_h = [x_h; y; z_h]\ \text{(rows)}

    ``R_h @ w`` gives a world vector in (forward, up, right) heading coordinates.
    """
    d = np.asarray(p_HR, dtype=float) - np.asarray(p_HL, dtype=float)
    z_h = np.array([d[0], 0.0, d[2]])
    z_h /= np.linalg.norm(z_h)
    x_h = np.cross(_Y, z_h)
    return np.vstack([x_h, _Y, z_h])


def com_to_ankle(R_h, p_T, p_A) -> np.ndarray:
    """``d_X = R_h (p_T − p_AX)``: trunk COM relative to ankle joint X, heading frame [m]."""
    return np.asarray(R_h) @ (np.asarray(p_T, dtype=float) - np.asarray(p_A, dtype=float))


def trunk_pitch_roll(R_h, p_T, p_HL, p_HR) -> tuple[float, float]:
    """Trunk pitch ``TrunkRot_sag`` and roll ``TrunkRot_lat`` [rad] (MODEL_SPEC §2.10).

    * pitch: ``n = R_h p_T − ½(R_h p_HL + R_h p_HR)`` with ``n_z := 0``, normalised;
      ``TrunkRot_sag = −sgn(n_x) acos(n_y)`` -- negative = forward lean;
    * roll: ``n = normalize(R_h (p_HR − p_HL))``; ``TrunkRot_lat = −sgn(n_y) acos(n_z)``
      -- positive = right hip lower.
    """
    R_h = np.asarray(R_h)
    p_HL = np.asarray(p_HL, dtype=float)
    p_HR = np.asarray(p_HR, dtype=float)
    n = R_h @ np.asarray(p_T, dtype=float) - 0.5 * (R_h @ p_HL + R_h @ p_HR)
    n[2] = 0.0
    n /= np.linalg.norm(n)
    sag = -_sgn(n[0]) * np.arccos(np.clip(n[1], -1.0, 1.0))
    m = R_h @ (p_HR - p_HL)
    m /= np.linalg.norm(m)
    lat = -_sgn(m[1]) * np.arccos(np.clip(m[2], -1.0, 1.0))
    return float(sag), float(lat)


def euler_xyz_intrinsic(R) -> np.ndarray:
    """Intrinsic X-Y-Z Euler angles ``[a, b, c]`` of ``R = Rx(a) Ry(b) Rz(c)`` [rad]
    (the trunk-sensor angles of MODEL_SPEC §2.10; ``R`` = trunk orientation in model axes)."""
    R = np.asarray(R, dtype=float)
    b = np.arcsin(np.clip(R[0, 2], -1.0, 1.0))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([a, b, c])


def body_frame_sensors(p_T, v_T, p_HL, p_HR, p_AL, p_AR) -> np.ndarray:
    """The first 11 raw body-frame signals of MODEL_SPEC §2.10:
    ``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat]`` (before the rate filters and
    the LPF_0.01; the 13-vector appends the two DER_0.015 rates)."""
    R_h = heading_frame(p_HL, p_HR)
    sag, lat = trunk_pitch_roll(R_h, p_T, p_HL, p_HR)
    return np.concatenate(
        [
            com_to_ankle(R_h, p_T, p_AL),
            com_to_ankle(R_h, p_T, p_AR),
            R_h @ np.asarray(v_T, dtype=float),
            [sag, lat],
        ]
    )


# ----------------------------------------------------------------------------------------
# Compiled kernel (same formulas, scalar code): what the Vestibular block calls every period.
# tests/test_walking_blocks.py checks it against the readable functions above.
# ----------------------------------------------------------------------------------------
@njit(cache=True)
def raw_sensors(p_T, v_T, w_T, R_MT, p_HL, p_HR, p_AL, p_AR):
    """``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat, p_T(3), v_T(3), ω_T(3), EulerXYZ(3)]`` (23)."""
    out = np.empty(N_BODY_RAW + N_WORLD)
    dx, dz = p_HR[0] - p_HL[0], p_HR[2] - p_HL[2]
    nrm = np.sqrt(dx * dx + dz * dz)
    zx, zz = dx / nrm, dz / nrm
    # x_h = y × z_h = (z_z, 0, −z_x); rows of R_h: x_h, y, z_h
    xx, xz = zz, -zx

    def h(v0, v1, v2):
        return xx * v0 + xz * v2, v1, zx * v0 + zz * v2

    for k, pA in enumerate((p_AL, p_AR)):
        a, b, c = h(p_T[0] - pA[0], p_T[1] - pA[1], p_T[2] - pA[2])
        d = D_LEFT if k == 0 else D_RIGHT
        out[d], out[d + 1], out[d + 2] = a, b, c
    out[V_HEADING], out[V_HEADING + 1], out[V_HEADING + 2] = h(v_T[0], v_T[1], v_T[2])
    # pitch: n = R_h (p_T − mid-hip), n_z := 0
    n0, n1, _ = h(p_T[0] - 0.5 * (p_HL[0] + p_HR[0]), p_T[1] - 0.5 * (p_HL[1] + p_HR[1]), p_T[2] - 0.5 * (p_HL[2] + p_HR[2]))
    nn = np.sqrt(n0 * n0 + n1 * n1)
    ny = min(max(n1 / nn, -1.0), 1.0)
    out[TRUNK_ROT_SAG] = -(1.0 if n0 >= 0.0 else -1.0) * np.arccos(ny)
    m0, m1, m2 = h(p_HR[0] - p_HL[0], p_HR[1] - p_HL[1], p_HR[2] - p_HL[2])
    mm = np.sqrt(m0 * m0 + m1 * m1 + m2 * m2)
    mz = min(max(m2 / mm, -1.0), 1.0)
    out[TRUNK_ROT_LAT] = -(1.0 if m1 / mm >= 0.0 else -1.0) * np.arccos(mz)
    w0 = N_BODY_RAW  # then the world sensors, in WORLD_SENSOR_NAMES order
    for i in range(3):
        out[w0 + 0 + i] = p_T[i]
        out[w0 + 3 + i] = v_T[i]
        out[w0 + 6 + i] = w_T[i]
    out[w0 + 9] = np.arctan2(-R_MT[1, 2], R_MT[2, 2])
    out[w0 + 10] = np.arcsin(min(max(R_MT[0, 2], -1.0), 1.0))
    out[w0 + 11] = np.arctan2(-R_MT[0, 1], R_MT[0, 0])
    return out


@njit(cache=True)
def vestibular_kernel(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB, R_MW):
    """:func:`raw_sensors` of plant state ``x`` (compiled kinematics, model axes ``R_MW``)."""
    R, p, v, w = chain_kinematics(x, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)
    R_MT = np.empty((3, 3))
    mat3_into(R_MW, R[0], R_MT)
    (hl, hr), (al, ar) = THIGH_ROWS, FOOT_ROWS
    return raw_sensors(mat_vec(R_MW, p[0]), mat_vec(R_MW, v), mat_vec(R_MW, w), R_MT, mat_vec(R_MW, p[hl]), mat_vec(R_MW, p[hr]),
                       mat_vec(R_MW, p[al]), mat_vec(R_MW, p[ar]))


# --------------------------------------------------------------------------------------
# Vestibular system, §2.10
# --------------------------------------------------------------------------------------
SENSOR_TAU = float(_FILTERS["body_frame_sensors"]["tau"])  # 0.01 s
RATE_TAU = 0.015  # DER_0.015 of the trunk angles, §2.10 (s/(0.015 s + 1))


def _require_floating(body: Body, who: str) -> None:
    if body.fixed_trunk:
        raise ValueError(f"{who} needs a floating-trunk Body (add_body(fixed_trunk=False))")


class Vestibular(LeafSystem):
    """The "Vestibular System" of MODEL_SPEC §2.10: raw (unfiltered, undelayed) sensors.

    Input ``state`` (nq + nv): the plant state of a FLOATING-trunk :class:`Body`.
    Compiled kinematics of the plant state (stateless); formulas of :mod:`walker.sensors.vestibular`.

    Outputs (model axes, m, m/s, rad, rad/s; direct feedthrough from ``state``):

    * ``raw_sensors`` (23): ``[body_sensors_raw, world_sensors_raw]``, the one port the
      walking diagram reads (C++ selections split it, :func:`add_vestibular`); the three
      below are its parts, for analysis:

    * ``body_sensors_raw`` (11): ``[d_L(3), d_R(3), v_h(3), TrunkRot_sag, TrunkRot_lat]``
      -- heading-frame trunk-COM-minus-ankle vectors, heading-frame trunk-COM velocity,
      trunk pitch (negative = forward lean) and roll (positive = right hip lower). These
      are the first 11 entries of §2.10's 13-vector; the two rates exist only as
      ``DER_0.015`` of the raw angles, so :func:`add_vestibular` appends them;
    * ``trunk_pitch_roll_raw`` (2): ``[TrunkRot_sag, TrunkRot_lat]``, the inputs of the rate
      filters;
    * ``world_sensors_raw`` (12): ``[p_T(3), v_T(3), ω_T(3), EulerXYZ(3)]``: trunk COM
      position, velocity, angular velocity (world axes) and intrinsic X-Y-Z Euler angles
      ``R_MT = Rx(a) Ry(b) Rz(c)``.
    """

    def __init__(self, body: Body):
        super().__init__()
        _require_floating(body, "Vestibular")
        self._body = body
        self._plant = body.plant
        self._R_MW = np.ascontiguousarray(R_WM.matrix().T)
        self._hips = tuple(body.thigh_frames[leg] for leg in LEGS)
        self._ankles = tuple(body.foot_frames[leg] for leg in LEGS)
        self._chain = body.chain_constants()
        self.state_port = self.DeclareVectorInputPort("state", body.num_plant_states)
        cache = self.DeclareCacheEntry(
            "raw vestibular signals [body 11, world 12]",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(N_BODY_RAW + N_WORLD)), calc=self._CalcRaw),
            prerequisites_of_calc={self.state_port.ticket()},
        )
        self._cache = cache
        from_cache = {cache.ticket()}
        # computed directly, not through the cache: one callback per step instead of two
        self.raw_sensors_port = self.DeclareVectorOutputPort(
            "raw_sensors", N_BODY_RAW + N_WORLD, lambda c, o: o.SetFromVector(self.sensors(self.state_port.Eval(c))),
            prerequisites_of_calc={self.state_port.ticket()},
        )
        self.body_sensors_raw_port = self.DeclareVectorOutputPort(
            "body_sensors_raw", N_BODY_RAW, lambda c, o: o.SetFromVector(self._raw(c)[:N_BODY_RAW]),
            prerequisites_of_calc=from_cache,
        )
        self.trunk_pitch_roll_raw_port = self.DeclareVectorOutputPort(
            "trunk_pitch_roll_raw", 2, lambda c, o: o.SetFromVector(self._raw(c)[TRUNK_ROT_SAG : TRUNK_ROT_LAT + 1]), prerequisites_of_calc=from_cache
        )
        self.world_sensors_raw_port = self.DeclareVectorOutputPort(
            "world_sensors_raw", N_WORLD, lambda c, o: o.SetFromVector(self._raw(c)[N_BODY_RAW:]),
            prerequisites_of_calc=from_cache,
        )

    def _raw(self, context) -> np.ndarray:
        return self._cache.Eval(context)

    def sensors(self, x) -> np.ndarray:
        """Plain-function form: ``[body 11, world 12]`` for plant state ``x`` (compiled
        kinematics, :func:`walker.sensors.vestibular.vestibular_kernel`; equal to :meth:`sensors_drake`)."""
        return vestibular_kernel(np.asarray(x, float), *self._chain, self._R_MW)

    def sensors_drake(self, x) -> np.ndarray:
        """:meth:`sensors` with Drake's kinematics on a fresh plant context (reference; not what the
        block evaluates, so it keeps no plant context of its own)."""
        plant = self._plant
        ctx = plant.CreateDefaultContext()
        plant.SetPositionsAndVelocities(ctx, x)
        trunk = self._body.trunk
        X_WT = trunk.EvalPoseInWorld(ctx)
        V_WT = trunk.EvalSpatialVelocityInWorld(ctx)
        RT = self._R_MW
        p_T = RT @ X_WT.translation()
        v_T = RT @ V_WT.translational()
        w_T = RT @ V_WT.rotational()
        R_MT = RT @ X_WT.rotation().matrix()
        p_HL, p_HR = (RT @ f.CalcPoseInWorld(ctx).translation() for f in self._hips)
        p_AL, p_AR = (RT @ f.CalcPoseInWorld(ctx).translation() for f in self._ankles)
        # compiled form of body_frame_sensors + euler_xyz_intrinsic (walker.sensors.vestibular)
        return raw_sensors(p_T, v_T, w_T, R_MT, p_HL, p_HR, p_AL, p_AR)

    def _CalcRaw(self, context, value):
        value.get_mutable_value()[:] = self.sensors(self.state_port.Eval(context))


@dataclass
class VestibularSubsystems:
    """What :func:`add_vestibular` added; ``body_sensors`` / ``world_sensors`` are the
    filtered 13- / 12-vector output ports of §2.10."""

    vestibular: Vestibular
    rate_filter: object  # DER_0.015, 2 channels (C++ LinearSystem)
    body_mux: Multiplexer  # [raw 11, rates 2] -> 13
    body_filter: object  # LPF_0.01, 13 channels, IC init_sensor_body
    world_filter: object  # LPF_0.01, 12 channels, IC init_sensor_world

    @property
    def body_sensors(self) -> OutputPort:
        return self.body_filter.get_output_port()

    @property
    def world_sensors(self) -> OutputPort:
        return self.world_filter.get_output_port()


def add_vestibular(
    builder: DiagramBuilder, body: Body, period: float, *, rate_filter_start: str = "as_built", name: str = "vestibular",
    state: OutputPort | None = None,
) -> VestibularSubsystems:
    """Add :class:`Vestibular` with its filters, fed by ``body.plant``'s state (MODEL_SPEC §2.10).

    Signal flow (C++ selections and filters of :mod:`walker.sensors.filters`, period ``period``)::

        plant.state ─► Vestibular.raw_sensors (23) ─┬─ [0:11] body raw ──────────────────┐
                                                    ├─ [9:11] pitch, roll ─► DER_0.015 ─┴► Mux ─► LPF_0.01 (13) ─► body_sensors
                                                    └─ [11:23] world raw ─────────────────────► LPF_0.01 (12) ─► world_sensors

    i.e. TrunkRotVel = LPF_0.01(DER_0.015(raw angle)), the angles LPF_0.01(raw angle)
    (§8 item 20). LPF initial states: ``init_sensor_body`` (rates 0) and
    ``init_sensor_world``.

    Args:
        rate_filter_start: ``"as_built"`` -- DER filters at zero state (their first output is
            TrunkRot/0.015 ≈ −11 rad/s for the pitch, the reference start-up spike, §2.9);
            ``"settled"`` -- DER states at the initial angles of ``init_sensor_body`` (no spike).
        name: prefix of the added subsystems' names.
        state: the plant-state output port in ``builder`` to read (default ``body.plant``'s own,
            when the plant is in ``builder``; a layer sub-diagram passes its exported input on).
    """
    _require_floating(body, "add_vestibular")
    if rate_filter_start not in ("as_built", "settled"):
        raise ValueError(f"rate_filter_start must be 'as_built' or 'settled', got {rate_filter_start!r}")
    init_body, init_world = mat_file("init_sensor_body"), mat_file("init_sensor_world")
    vest = builder.AddSystem(Vestibular(body))
    vest.set_name(name)
    der = filtered_derivative(RATE_TAU, 2, period)
    der.set_name(f"{name}_trunk_rate_der_0.015s")
    if rate_filter_start == "settled":
        der.configure_default_state(init_body[TRUNK_ROT_SAG : TRUNK_ROT_LAT + 1].copy())
    builder.AddSystem(der)
    mux = builder.AddSystem(Multiplexer([N_BODY_RAW, 2]))
    mux.set_name(f"{name}_body_sensor_mux")
    lpf_body = low_pass_filter(SENSOR_TAU, N_BODY, period, init_body)
    lpf_body.set_name(f"{name}_body_sensors_lpf_0.01s")
    builder.AddSystem(lpf_body)
    lpf_world = low_pass_filter(SENSOR_TAU, N_WORLD, period, init_world)
    lpf_world.set_name(f"{name}_world_sensors_lpf_0.01s")
    builder.AddSystem(lpf_world)
    builder.Connect(body.plant.get_state_output_port() if state is None else state, vest.state_port)

    def select(first, size, what):
        M = np.zeros((size, N_BODY_RAW + N_WORLD))
        M[np.arange(size), first + np.arange(size)] = 1.0
        gain = builder.AddSystem(MatrixGain(M))
        gain.set_name(f"{name}_{what}")
        builder.Connect(vest.raw_sensors_port, gain.get_input_port())
        return gain.get_output_port()

    builder.Connect(select(TRUNK_ROT_SAG, 2, "trunk_pitch_roll_raw"), der.get_input_port())
    builder.Connect(select(0, N_BODY_RAW, "body_sensors_raw"), mux.get_input_port(0))
    builder.Connect(der.get_output_port(), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), lpf_body.get_input_port())
    builder.Connect(select(N_BODY_RAW, N_WORLD, "world_sensors_raw"), lpf_world.get_input_port())
    return VestibularSubsystems(vest, der, mux, lpf_body, lpf_world)
