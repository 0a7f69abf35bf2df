r"""The walking controller as ONE discrete Drake system: the fast path of :func:`walker.diagrams.build_walker`.

The block diagram of :func:`walker.diagrams.build_walker` is the model's reference form: about
thirty blocks, twenty of them Python ``LeafSystem`` callbacks per 1-ms step (~5 µs of framework
each) around compiled kernels. :class:`FusedController` runs the *same kernels* on a packed
state vector in one system with one periodic discrete update, so a step costs two Python
callbacks (the output and the update) and two compiled calls.

Semantics (what makes it equal to the block diagram)
----------------------------------------------------
Every block of the walking diagram is discrete with the same period ``h`` and offset 0, or
stateless. At an update time ``t_k`` Drake evaluates every output from the states at ``t_k``
(the blocks' outputs, direct feedthrough included), then replaces every state by its update
computed from those outputs. So the whole controller is

.. math::

    y_k = g(x_k, c_k),\qquad c_{k+1} = f(t_k, x_k, c_k, \dot v_k, y_k)

with ``x`` the plant state, ``c`` the stack of all block states, ``v̇`` the plant's generalized
acceleration (read by the planner) and ``y`` every block output. :func:`fused_signals_into` is ``g``
(one call: every output of every block, in the block diagram's order of evaluation, with the same
floating-point operations), :func:`fused_update_into` is ``f``. The C++ blocks in between are
reproduced exactly: ``MatrixGain`` selections and demultiplexers are copies, the first-order
``LinearSystem`` filters compute ``x' = a x + (1 − a) u`` and the filtered derivative
``y = (−1/τ) x + (1/τ) u``, the ``Adder`` ``τ_muscle + τ_limit``.

Blocks and their states (``c``, :data:`STATE_LAYOUT`)
----------------------------------------------------

=====================================  =======================================  =========
block (block diagram)                  state                                    size
=====================================  =======================================  =========
``state_estimate`` LPF 0.01 s          q̂, q̂̇ (internal model input)             16
``vestibular`` DER 0.015 s             trunk pitch/roll rate filter             2
``vestibular`` body LPF 0.01 s         13 body-frame sensors (§2.10)            13
``vestibular`` world LPF 0.01 s        12 world sensors (base state)            12
``gait_state_machine``                 [FSM state, entry time, phase id,        4
                                       trailing_stance]
``balance_control``                    hip pitch / roll target LPFs             2
``planner``                            minimum-jerk plan + desired accel.       34 + 8
``stretch_reflex``                     LPF u, DER u, LPF l_ce, LPF v_ce         88
``muscles``                            A, l_ce                                  44
``heading_control`` (option)           turn-rate filter DER_τ (proportional     1
                                       law, unused otherwise)
``balance_frame`` (option)             frame reference + 6 filtered sensors     8
``stance_reflexes_left/right``         delay ring buffers                       2 × (1 + 17·26)
stateless                              joint_state, Vestibular, ContactSensor,
                                       HeadingControl (option, off by default),
                                       InverseDynamics, ForceDistribution,
                                       InverseMuscleModel, LegSelector,
                                       MusculoskeletalGeometry, MuscleTorques,
                                       JointLimits, Adder, MatrixGains
=====================================  =======================================  =========

The FSM's six outputs, state groups of the block, are functions of these four numbers.
:func:`build_fused_walker` wires the system to the plant and splits its one output vector
(:data:`SIGNAL_LAYOUT`) in C++ into the plant's applied generalized force and the signals that
``walker walk`` logs, under the block diagram's logger names. The plant's
``applied_spatial_force`` input stays free (pushes).

Equality with the block diagram is tested in ``tests/test_fused.py`` (1 s of the default walk,
plant and controller signals to 1e-9); on one machine the default 20-s walk is bit-identical.

Limits: ``force_distribution = "nnls"`` (scipy) is not compiled, use the block diagram; the
fixed-trunk diagram is not fused; block-wise analysis (a block's ports, its own context) needs
the block diagram, :class:`FusedWalkerDiagram` has no per-block handles. The two kernels take
about 50 s of CPU to compile the first time with the kernels they call (then cached, ``cache=True``;
numba re-optimises the whole call tree of each): on a first run a second process compiles
:data:`PARALLEL_COMPILE` meanwhile (:func:`compile_in_background`; ``WALKER_PARALLEL_COMPILE=0``
turns it off).
"""
from __future__ import annotations

import atexit
import multiprocessing
import os
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numba import njit
from numba.core import types as nbt
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, InputPort, LeafSystem
from pydrake.systems.primitives import Demultiplexer, LogVectorOutput, VectorLogSink

from .body import plant as body_mod
from .body.obstacles import ObstacleContactMonitor, add_obstacle_monitor
from .body.perturbation import PushPulse
from .body.kinematics import FOOT_ROWS as _FOOT_ROWS, THIGH_ROWS, chain_kinematics, mat3_into, mat_vec
from .body.plant import R_WM, Body, _joint_limit_kernel
from .diagrams import (STATE_ESTIMATE_TAU, check_contact_solver, finish_diagram, reflex_udot_state0, set_walking_initial_plant_state,
                       state_estimate_initial)
from .model.params import N_JOINTS, N_MUSCLES, N_MUSCLES_LEG, initial_joint_angles, mat_file
from .muscles.mtu import GEOMETRY_SIZE, MuscleBank, _bank_signals, _muscle_state_step, _torque_of, geometry_outputs, mtu_lengths
from .sensors import balance_frame
from .sensors.contact import ContactSensor, contact_flags_of, sphere_heights_kernel
from .sensors.filters import lowpass_coefficient
from .sensors.layout import N_BODY, N_BODY_RAW, N_WORLD, TRUNK_ROT_SAG
from .sensors.vestibular import RATE_TAU, SENSOR_TAU, Vestibular, raw_sensors
from .spinal.stance_reflexes import ROW_SIZE, DelayedStanceReflexes, _delayed_stimulation, _push_sensors
from .spinal.stretch_reflex import S_SW_MAX, S_SW_MIN, StretchReflex, _reflex_filter_step, _reflex_output
from .supraspinal import minjerk
from .supraspinal.balance import BalanceControl, _balance_step, rotated_balance_step, swing_targets
from .supraspinal.obstacle import OVERRIDE_SIZE, apply_override, check_override
from .supraspinal.heading import (HEADING_SLOT, initial_heading, LAWS as HEADING_LAWS, LEFT_TURN_LATERAL, YAW_RATE_SLOT, HeadingControl,
                                  apply_heading_offset, heading_offset, heading_rate, proportional_offset)
from .supraspinal.internal_model import (FL_FV_FLOOR, FORCE_DISTRIBUTION_METHODS, InverseDynamics, _MC, _base_state_into,
                                         _inverse_muscle, _scatter_joints, distribute_forces, leg_inverse_dynamics)
from .supraspinal.planner import ACCEL_LIMIT, FREEZE_BELOW, check_horizon
from .supraspinal.state_machine import STEP_DURATION, GaitStateMachine
from .supraspinal.step_timing import early_swing_ends

# --------------------------------------------------------------------------------------
# layouts (module constants: numba freezes them into the kernels)
# --------------------------------------------------------------------------------------
_NJ, _NM = N_JOINTS, N_MUSCLES


def _layout(parts):
    out, k = {}, 0
    for name, n in parts:
        out[name] = (k, n)
        k += n
    return out, k


#: the controller state ``c``: name -> (offset, size); the two stance ring buffers follow at the end
STATE_LAYOUT, _STATE_FIXED = _layout((
    ("state_estimate", 2 * _NJ), ("trunk_rate_der", 2), ("body_sensors", N_BODY), ("world_sensors", N_WORLD),
    ("fsm", 4), ("balance", 2), ("planner", minjerk.STATE_SIZE), ("desired_acceleration", _NJ),
    ("stretch_reflex", 4 * _NM), ("muscles", 2 * _NM), ("heading_filter", 1), ("balance_frame", balance_frame.STATE_SIZE),
))
C_EST, C_DER, C_BODY, C_WORLD, C_FSM, C_BAL, C_PLAN, C_DACC, C_REFL, C_MUS, C_HEAD, C_BFRAME = (STATE_LAYOUT[k][0] for k in STATE_LAYOUT)
C_STANCE = _STATE_FIXED  # left buffer, then right buffer (each 1 + depth · ROW_SIZE)

#: the output vector: the logged signals first (logger name -> (offset, size)), then every other
#: block output; the plant's generalized force (nv) is appended at the end
SIGNAL_LAYOUT, SIGNAL_FIXED = _layout((
    ("contact", 2), ("fsm_state", 1), ("target", 3 * _NJ), ("desired_acceleration", _NJ), ("stimulation", _NM),
    ("muscle_force", _NM), ("body_sensors", N_BODY),
    ("joint_state", 2 * _NJ), ("raw_sensors", N_BODY_RAW + N_WORLD), ("trunk_rate", 2), ("geometry", GEOMETRY_SIZE),
    ("muscle_signals", 5 * _NM), ("desired_torque", _NJ), ("desired_muscle_force", _NM), ("desired_stimulation", _NM),
    ("descending_command", _NM), ("swing_stimulation", _NM), ("stance_stimulation_left", N_MUSCLES_LEG),
    ("stance_stimulation_right", N_MUSCLES_LEG), ("muscle_torque", _NJ), ("limit_torque", _NJ), ("joint_torque", _NJ),
    ("phase", 2), ("left_stance", 1), ("early", 1), ("swing_mask", _NJ), ("trailing_stance", 1),
    ("balance_frame_raw", balance_frame.RAW_SIZE),
))
(W_CONTACT, W_FSM, W_TARGET, W_DACC, W_STIM, W_FORCE, W_BODY, W_JS, W_RAW, W_RATE, W_GEO, W_MSIG, W_TAUD, W_FDES, W_SDES,
 W_U, W_SSW, W_SSTL, W_SSTR, W_TAUM, W_TAUL, W_TAU, W_PHASE, W_LEFT, W_EARLY, W_MASK, W_TRAIL, W_BFRAME) = (
    SIGNAL_LAYOUT[k][0] for k in SIGNAL_LAYOUT)
W_GF = SIGNAL_FIXED  # generalized force (nv)
assert W_SSTR == W_SSTL + N_MUSCLES_LEG  # the stance stimulations, left then right (one loop writes both)
#: the logged signals of :func:`walker.diagrams.build_walker` besides ``plant_state``
LOGGED = ("contact", "fsm_state", "target", "desired_acceleration", "stimulation", "muscle_force", "body_sensors")

_NL = N_MUSCLES_LEG
_G_LMTU, _G_VMTU, _G_R = W_GEO, W_GEO + _NM, W_GEO + 2 * _NM
_M_F, _M_FL, _M_FV, _M_VCE, _M_LCE = (W_MSIG + k * _NM for k in range(5))

# float constants ``fc`` (indices)
(F_H, F_A_EST, F_B_EST, F_A_DER, F_B_DER, F_CINV_DER, F_A_SEN, F_B_SEN, F_A_BAL, F_A_REFL, F_REFL_TAU, F_KL, F_KV, F_HH,
 F_DUR_EARLY, F_DUR_LATE, F_EARLY_SWING, F_DOUBLE_SUPPORT, F_FLOOR, F_GROUND, F_RADIUS, F_LIM_K, F_LIM_W,
 F_FREEZE, F_ACC_LIMIT, F_HEAD_OFFSET, F_HEAD_BAND, F_HEAD_DESIRED, F_HEAD_SIGN, F_PLAN_HORIZON, F_TIMING_MIN,
 F_TIMING_LO, F_TIMING_HI, F_HEAD_LAW, F_HEAD_KP, F_HEAD_KD, F_HEAD_A, F_HEAD_B, F_HEAD_CINV, F_BFRAME_MODE, F_A_BFRAME,
 F_BFRAME_MAX_YAW) = range(42)
N_FC = 42
# int constants ``ic``
I_NQ, I_NV, I_ITER, I_SUBSTEPS, I_CIQ, I_CIVX, I_RIQ, I_RIV = range(8)
N_IC = 8


# --------------------------------------------------------------------------------------
# packed constants: one float and one int array (numba's dispatch costs ~0.3 µs per argument)
# --------------------------------------------------------------------------------------
#: the float blocks of ``cf``, in order, with their shapes (``xc0``, the controller plant's state, last)
FLOAT_BLOCKS = (
    ("fc", (N_FC,)), ("R_PF", (8, 3, 3)), ("p_PF", (8, 3)), ("axes", (8, 3)), ("R_MB", (8, 3, 3)), ("p_MB", (8, 3)),
    ("R_MW", (3, 3)), ("points", (3, 4)), ("R_WM", (3, 3)), ("rR_PF", (8, 3, 3)), ("rp_PF", (8, 3)),
    ("raxes", (8, 3)), ("rR_MB", (8, 3, 3)), ("rp_MB", (8, 3)), ("rmass", (8,)), ("rcom", (8, 3)), ("rI", (8, 3, 3)),
    ("ra_trunk", (3,)), ("F_max", (_NM,)), ("q_min", (_NJ,)), ("q_max", (_NJ,)), ("p", (53,)), ("inv_lopt_l", (_NL,)),
    ("inv_lopt_r", (_NL,)), ("mus", (2,)), ("obstacle", (OVERRIDE_SIZE,)), ("xc0", (-1,)),
)
#: the int blocks of ``ci``, in order, with their sizes
INT_BLOCKS = (("ic", N_IC), ("qj", _NJ), ("vj", _NJ), ("q_index", _NJ), ("cqi", _NJ), ("cxvi", _NJ), ("cvi", _NJ),
              ("rnea_qi", _NJ), ("rnea_qd", _NJ), ("backs", 4), ("chain", 2))


def _offsets(sizes):
    out, k = [], 0
    for n in sizes:
        out.append(k)
        k += n
    return out


# offsets of the blocks: compile-time constants of the kernels (slicing with constants costs nothing to compile)
(O_FC, O_RPF, O_PPF, O_AXES, O_RMB, O_PMB, O_RMW, O_POINTS, O_RWM, O_RRPF, O_RPPF, O_RAXES, O_RRMB, O_RPMB, O_RMASS, O_RCOM,
 O_RI, O_RATR, O_FMAX, O_QMIN, O_QMAX, O_P, O_LOPTL, O_LOPTR, O_MUS, O_OBST, O_XC0) = _offsets(
    [int(np.prod(shape)) if shape != (-1,) else 0 for _, shape in FLOAT_BLOCKS])
(J_IC, J_QJ, J_VJ, J_QINDEX, J_CQI, J_CXVI, J_CVI, J_RQI, J_RQD, J_BACKS, J_CHAIN) = _offsets([n for _, n in INT_BLOCKS])


def pack_constants(floats: dict, ints: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(cf, ci)``: the named constant arrays of :data:`FLOAT_BLOCKS` / :data:`INT_BLOCKS`,
    flattened in that order (values unchanged; sizes checked)."""
    cf, ci = [], []
    for name, shape in FLOAT_BLOCKS:
        a = np.ascontiguousarray(floats[name], dtype=float).ravel()
        if shape != (-1,) and a.size != int(np.prod(shape)):
            raise ValueError(f"constant {name}: expected shape {shape}, got {a.size} values")
        cf.append(a)
    for name, n in INT_BLOCKS:
        a = np.ascontiguousarray(ints[name], dtype=np.int64).ravel()
        if a.size != n:
            raise ValueError(f"constant {name}: expected {n} values, got {a.size}")
        ci.append(a)
    return np.concatenate(cf), np.concatenate(ci)


@njit(inline="always")
def _flag(x):
    return 1.0 if x else 0.0


@njit(cache=True)
def fused_signals_into(w, xp, c, cf, ci):
    """Every output of every block of the walking controller at one instant (the ``g`` of the
    module docstring), written into ``w`` (:data:`SIGNAL_LAYOUT`, then the generalized force):
    plant state ``xp``, controller state ``c``, constants ``cf``, ``ci`` (:func:`pack_constants`).

    One compiled function per path, writing into Drake's own output vector: every further level of
    compiled calls would repeat the optimisation of the whole call tree at compile time, and a
    returned array costs numba's boxing (~1 µs) at every call. The constants are sliced at
    fixed offsets (:data:`FLOAT_BLOCKS`, :data:`INT_BLOCKS`). Copies into ``w`` are explicit loops,
    not slice assignments ``w[i:j] = a``: numba builds shape checks and their error messages for
    each slice assignment, about a fifth of the first run's compile time in these kernels.
    """
    fc, ic, qj, vj = cf[O_FC:O_FC + N_FC], ci[J_IC:J_IC + N_IC], ci[J_QJ:J_QJ + _NJ], ci[J_VJ:J_VJ + _NJ]
    iq, iv, q_index = ci[J_CHAIN], ci[J_CHAIN + 1], ci[J_QINDEX:J_QINDEX + _NJ]
    R_PF, p_PF = cf[O_RPF:O_RPF + 72].reshape((8, 3, 3)), cf[O_PPF:O_PPF + 24].reshape((8, 3))
    axes, R_MB = cf[O_AXES:O_AXES + 24].reshape((8, 3)), cf[O_RMB:O_RMB + 72].reshape((8, 3, 3))
    p_MB, R_MW = cf[O_PMB:O_PMB + 24].reshape((8, 3)), cf[O_RMW:O_RMW + 9].reshape((3, 3))
    points, xc0, R_WM_ = cf[O_POINTS:O_POINTS + 12].reshape((3, 4)), cf[O_XC0:], cf[O_RWM:O_RWM + 9].reshape((3, 3))
    cqi, cxvi, cvi = ci[J_CQI:J_CQI + _NJ], ci[J_CXVI:J_CXVI + _NJ], ci[J_CVI:J_CVI + _NJ]
    rnea_qi, rnea_qd = ci[J_RQI:J_RQI + _NJ], ci[J_RQD:J_RQD + _NJ]
    rR_PF, rp_PF = cf[O_RRPF:O_RRPF + 72].reshape((8, 3, 3)), cf[O_RPPF:O_RPPF + 24].reshape((8, 3))
    raxes, rR_MB = cf[O_RAXES:O_RAXES + 24].reshape((8, 3)), cf[O_RRMB:O_RRMB + 72].reshape((8, 3, 3))
    rp_MB, rmass, rcom = cf[O_RPMB:O_RPMB + 24].reshape((8, 3)), cf[O_RMASS:O_RMASS + 8], cf[O_RCOM:O_RCOM + 24].reshape((8, 3))
    rI, ra_trunk, F_max = cf[O_RI:O_RI + 72].reshape((8, 3, 3)), cf[O_RATR:O_RATR + 3], cf[O_FMAX:O_FMAX + _NM]
    h_mus, K_l_mus = cf[O_MUS], cf[O_MUS + 1]
    q_min, q_max, backs, p = cf[O_QMIN:O_QMIN + _NJ], cf[O_QMAX:O_QMAX + _NJ], ci[J_BACKS:J_BACKS + 4], cf[O_P:O_P + 53]
    nq = ic[I_NQ]
    for i in range(w.shape[0]):
        w[i] = 0.0
    # joint_state (MatrixGain selection)
    js = np.empty(2 * _NJ)
    for k in range(_NJ):
        js[k] = xp[qj[k]]
        js[_NJ + k] = xp[nq + vj[k]]
    for i in range(2 * _NJ):
        w[W_JS + i] = js[i]
    # Vestibular.raw_sensors and ContactSensor.contact (one forward kinematics: both read the plant state)
    R, pp, v, om = chain_kinematics(xp, iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB)
    R_MT = np.empty((3, 3))
    mat3_into(R_MW, R[0], R_MT)
    (hl, hr), (al, ar) = THIGH_ROWS, _FOOT_ROWS
    raw_ = raw_sensors(mat_vec(R_MW, pp[0]), mat_vec(R_MW, v), mat_vec(R_MW, om), R_MT, mat_vec(R_MW, pp[hl]), mat_vec(R_MW, pp[hr]),
                       mat_vec(R_MW, pp[al]), mat_vec(R_MW, pp[ar]))
    for i in range(N_BODY_RAW + N_WORLD):
        w[W_RAW + i] = raw_[i]
    heights = sphere_heights_kernel(R[al], pp[al], R[ar], pp[ar], points, fc[F_GROUND])
    contact = contact_flags_of(heights, fc[F_RADIUS])
    for i in range(2):
        w[W_CONTACT + i] = contact[i]
    # the balance law's frame (walker.sensors.balance_frame; off = mode 0, the hips' heading frame)
    if fc[F_BFRAME_MODE] > 0.5:
        fr = balance_frame.frame_raw(
            int(fc[F_BFRAME_MODE] + 0.5), fc[F_BFRAME_MAX_YAW], c[C_BFRAME], c[C_BFRAME + 1], mat_vec(R_MW, pp[0]), mat_vec(R_MW, v),
            mat_vec(R_MW, pp[hl]), mat_vec(R_MW, pp[hr]), mat_vec(R_MW, pp[al]), mat_vec(R_MW, pp[ar]))
        for i in range(balance_frame.RAW_SIZE):
            w[W_BFRAME + i] = fr[i]
    # DER_0.015 output y = C x + D u (C = −1/τ, D = 1/τ)
    cinv = fc[F_CINV_DER]
    for i in range(2):
        w[W_RATE + i] = (-cinv) * c[C_DER + i] + cinv * raw_[9 + i]
    # filtered sensors: LPF outputs = states
    for i in range(N_BODY):
        w[W_BODY + i] = c[C_BODY + i]
    # gait state machine outputs
    s = int(c[C_FSM] + 0.5)
    left = s < 2
    early = s % 2 == 0
    w[W_FSM] = float(s)
    w[W_PHASE] = c[C_FSM + 2]
    w[W_PHASE + 1] = fc[F_DUR_EARLY] if early else fc[F_DUR_LATE]
    w[W_LEFT] = _flag(left)
    w[W_EARLY] = _flag(early)
    sw = 1 if left else 0
    for k in range(4):
        w[W_MASK + 4 * sw + k] = 1.0
    trailing = c[C_FSM + 3]
    w[W_TRAIL] = trailing
    # balance control target (feedthrough from the FSM flags), then the heading control's offset (off at 0)
    tgt = swing_targets(c[C_BAL], c[C_BAL + 1], left, early, p)
    if fc[F_HEAD_OFFSET] > 0.0:
        psi = c[C_WORLD + HEADING_SLOT]
        if fc[F_HEAD_LAW] > 0.5:  # proportional law; turn rate: DER_tau of the heading, or the sensed w_T_y (tau = 0)
            rate = heading_rate(psi, c[C_HEAD], fc[F_HEAD_CINV]) if fc[F_HEAD_CINV] > 0.0 else c[C_WORLD + YAW_RATE_SLOT]
            delta = proportional_offset(psi, rate, fc[F_HEAD_DESIRED], fc[F_HEAD_KP], fc[F_HEAD_KD], fc[F_HEAD_OFFSET])
        else:
            delta = heading_offset(psi, fc[F_HEAD_DESIRED], fc[F_HEAD_OFFSET], fc[F_HEAD_BAND])
        tgt = apply_heading_offset(tgt, delta, left, fc[F_HEAD_SIGN])
    for i in range(3 * _NJ):
        w[W_TARGET + i] = tgt[i]
    # obstacle avoidance: eq. (24) targets in scheduled early swings (ObstacleTargetOverride; off = phase ids -1)
    apply_override(w[W_TARGET:W_TARGET + 3 * _NJ], c[C_FSM + 2], left, early, cf[O_OBST:O_OBST + OVERRIDE_SIZE])
    # planner output (state)
    dacc = c[C_DACC:C_DACC + _NJ]
    for i in range(_NJ):
        w[W_DACC + i] = dacc[i]
    # musculoskeletal geometry and muscle signals
    geo = geometry_outputs(js)
    for i in range(GEOMETRY_SIZE):
        w[W_GEO + i] = geo[i]
    l_mtu = geo[:_NM]
    msig = _bank_signals(c[C_MUS:C_MUS + 2 * _NM], l_mtu)
    for i in range(5 * _NM):
        w[W_MSIG + i] = msig[i]
    for i in range(_NM):
        w[W_FORCE + i] = msig[i]
    # inverse dynamics on the state estimate, base = world sensors
    xc = xc0.copy()
    vdot = np.zeros(xc0.shape[0])
    _base_state_into(xc, c[C_WORLD:C_WORLD + N_WORLD], R_WM_, ic[I_CIQ], ic[I_CIVX])
    _scatter_joints(xc, vdot, c[C_EST:C_EST + 2 * _NJ], dacc, cqi, cxvi, cvi)
    tau_d = leg_inverse_dynamics(xc, dacc, ic[I_RIQ], ic[I_RIV], rnea_qi, rnea_qd, rR_PF, rp_PF, raxes, rR_MB,
                                 rp_MB, rmass, rcom, rI, ra_trunk)
    for i in range(_NJ):
        w[W_TAUD + i] = tau_d[i]
    # force distribution, inverse muscle model
    Rm = geo[2 * _NM:].reshape((_NJ, _NM))
    F_des = distribute_forces(tau_d, Rm, ic[I_ITER])
    for i in range(_NM):
        w[W_FDES + i] = F_des[i]
    S_des, u = _inverse_muscle(F_des, msig[_NM:2 * _NM], msig[2 * _NM:3 * _NM], msig[4 * _NM:],
                               F_max, fc[F_FLOOR], h_mus, K_l_mus)
    for i in range(_NM):
        w[W_SDES + i] = S_des[i]
        w[W_U + i] = u[i]
    # stretch reflex output (feedthrough from u)
    S_sw = _reflex_output(c[C_REFL:C_REFL + 4 * _NM], u, fc[F_REFL_TAU], fc[F_KL], fc[F_KV], fc[F_HH], S_SW_MIN, S_SW_MAX)
    for i in range(_NM):
        w[W_SSW + i] = S_sw[i]
    # stance reflexes (ring buffers + undelayed contralateral swing stimulation)
    nb = (c.shape[0] - C_STANCE) // 2
    for leg in range(2):  # left (0) reads the right leg's swing stimulation, right (1) the left's
        # (a loop, not two calls with the constants 11 and 0: numba compiles a callee once per literal argument)
        st = _delayed_stimulation(c[C_STANCE + leg * nb:C_STANCE + (leg + 1) * nb], backs, S_sw, (1 - leg) * _NL, p)
        for i in range(_NL):
            w[W_SSTL + leg * _NL + i] = st[i]
    st_l, st_r = w[W_SSTL:W_SSTL + _NL], w[W_SSTR:W_SSTR + _NL]
    # leg selector
    S = S_sw.copy()
    both = trailing > 0.5
    if left or both:
        for i in range(_NL):
            S[i] = st_l[i]
    if not left or both:
        for i in range(_NL):
            S[_NL + i] = st_r[i]
    for i in range(_NM):
        w[W_STIM + i] = S[i]
    # muscle torques + joint limits (Adder) -> generalized force (MatrixGain)
    tau_m = _torque_of(geo[2 * _NM:], msig[:_NM])
    tau_l = _joint_limit_kernel(js[:_NJ], js[_NJ:], q_min, q_max, fc[F_LIM_K], fc[F_LIM_W])
    for i in range(_NJ):
        w[W_TAUM + i] = tau_m[i]
        w[W_TAUL + i] = tau_l[i]
    for k in range(_NJ):
        t_k = tau_m[k] + tau_l[k]
        w[W_TAU + k] = t_k
        w[W_GF + vj[k]] = t_k


@njit(cache=True)
def fused_update_into(cn, t, c, w, vdot_plant, cf, ci):
    """The controller state one period on (the ``f`` of the module docstring), written into ``cn``,
    from the state ``c`` and the outputs ``w`` (:func:`fused_signals_into`) at time ``t`` [s], with
    the plant's generalized acceleration ``vdot_plant`` (the planner's q̈)."""
    fc, ic, vj = cf[O_FC:O_FC + N_FC], ci[J_IC:J_IC + N_IC], ci[J_VJ:J_VJ + _NJ]
    backs, p = ci[J_BACKS:J_BACKS + 4], cf[O_P:O_P + 53]
    inv_lopt_l, inv_lopt_r = cf[O_LOPTL:O_LOPTL + _NL], cf[O_LOPTR:O_LOPTR + _NL]
    for i in range(c.shape[0]):
        cn[i] = c[i]
    h = fc[F_H]
    # state estimate LPF (u = joint_state)
    a, b = fc[F_A_EST], fc[F_B_EST]
    for i in range(2 * _NJ):
        cn[C_EST + i] = a * c[C_EST + i] + b * w[W_JS + i]
    # vestibular filters: DER (u = raw pitch, roll), body LPF (u = [raw body 11, DER 2]), world LPF (u = raw world 12)
    a, b = fc[F_A_DER], fc[F_B_DER]
    for i in range(2):
        cn[C_DER + i] = a * c[C_DER + i] + b * w[W_RAW + TRUNK_ROT_SAG + i]
    a, b = fc[F_A_SEN], fc[F_B_SEN]
    for i in range(N_BODY_RAW):
        cn[C_BODY + i] = a * c[C_BODY + i] + b * w[W_RAW + i]
    for i in range(2):
        cn[C_BODY + N_BODY_RAW + i] = a * c[C_BODY + N_BODY_RAW + i] + b * w[W_RATE + i]
    for i in range(N_WORLD):
        cn[C_WORLD + i] = a * c[C_WORLD + i] + b * w[W_RAW + N_BODY_RAW + i]
    # gait state machine (GaitStateMachine._DoUpdate)
    s = int(c[C_FSM] + 0.5)
    t_entry, phase_id = c[C_FSM + 1], c[C_FSM + 2]
    tol = 0.5 * h
    if s % 2 == 0:
        s_next = s + 1 if t - t_entry >= fc[F_EARLY_SWING] - tol else s
        if fc[F_TIMING_MIN] > 0.0 and s_next == s and early_swing_ends(
                t - t_entry, fc[F_EARLY_SWING], tol, c[C_BODY:C_BODY + N_BODY], s < 2, fc[F_TIMING_MIN], fc[F_TIMING_LO],
                fc[F_TIMING_HI]):
            s_next = s + 1  # the XcoM step timing (walker.supraspinal.step_timing)
    else:
        swing_contact = (w[W_CONTACT + 1] > 0.5) if s == 1 else (w[W_CONTACT] > 0.5)
        s_next = (s + 1) % 4 if swing_contact else s
    if s_next != s:
        cn[C_FSM], cn[C_FSM + 1], cn[C_FSM + 2] = float(s_next), t, phase_id + 1.0
        cn[C_FSM + 3] = _flag(fc[F_DOUBLE_SUPPORT] > 0.0 and s_next % 2 == 0)
    elif c[C_FSM + 3] > 0.5 and t - t_entry >= fc[F_DOUBLE_SUPPORT] - 0.5 * h:
        cn[C_FSM + 3] = 0.0
    left, early = w[W_LEFT] > 0.5, w[W_EARLY] > 0.5
    # balance control target filters (input: filtered body sensors = LPF state)
    if fc[F_BFRAME_MODE] > 0.5:  # the law reads d and v in the balance frame (walker.sensors.balance_frame)
        sb = balance_frame.balance_sensors(c[C_BODY:C_BODY + N_BODY], c[C_BFRAME:C_BFRAME + balance_frame.STATE_SIZE])
        bal = rotated_balance_step(c[C_BAL:C_BAL + 2], fc[F_A_BAL], sb, left, early, p,
                                   w[W_BFRAME + balance_frame.RAW_SIZE - 1])
        fs = balance_frame.frame_step(
            c[C_BFRAME:C_BFRAME + balance_frame.STATE_SIZE], w[W_BFRAME:W_BFRAME + balance_frame.RAW_SIZE], fc[F_A_BFRAME],
            fc[F_A_SEN])
        for i in range(balance_frame.STATE_SIZE):
            cn[C_BFRAME + i] = fs[i]
    else:
        bal = _balance_step(c[C_BAL:C_BAL + 2], fc[F_A_BAL], c[C_BODY:C_BODY + N_BODY], left, early, p)
    for i in range(2):
        cn[C_BAL + i] = bal[i]
    # planner (q̈ = MatrixGain selection of the plant's generalized acceleration)
    qdd = np.empty(_NJ)
    for k in range(_NJ):
        qdd[k] = vdot_plant[vj[k]]
    s_plan, acc = minjerk.planner_step(c[C_PLAN:C_PLAN + minjerk.STATE_SIZE], w[W_JS:W_JS + 2 * _NJ], qdd,
                                       w[W_TARGET:W_TARGET + 3 * _NJ], w[W_PHASE], w[W_PHASE + 1], h, fc[F_FREEZE],
                                       w[W_MASK:W_MASK + _NJ], fc[F_ACC_LIMIT], 0.0 if early else fc[F_PLAN_HORIZON])
    for i in range(minjerk.STATE_SIZE):
        cn[C_PLAN + i] = s_plan[i]
    for i in range(_NJ):
        cn[C_DACC + i] = acc[i]
    # stretch reflex filters
    refl = _reflex_filter_step(c[C_REFL:C_REFL + 4 * _NM], w[W_U:W_U + _NM], w[_M_LCE:_M_LCE + _NM],
                               w[_M_VCE:_M_VCE + _NM], fc[F_A_REFL])
    for i in range(4 * _NM):
        cn[C_REFL + i] = refl[i]
    # stance ring buffers (empty row at t = 0)
    nb = (c.shape[0] - C_STANCE) // 2
    F = w[_M_F:_M_F + _NM]
    l_ce = w[_M_LCE:_M_LCE + _NM]
    body = c[C_BODY:C_BODY + N_BODY]
    empty = t < 0.5 * h
    for leg in range(2):  # left (0), right (1): a loop, one compiled _push_sensors (see fused_signals_into)
        ring = _push_sensors(c[C_STANCE + leg * nb:C_STANCE + (leg + 1) * nb], F, l_ce, body, leg * _NL,
                             inv_lopt_l if leg == 0 else inv_lopt_r, -1.0 if leg == 0 else 1.0, empty)
        for i in range(nb):
            cn[C_STANCE + leg * nb + i] = ring[i]
    # muscles
    mus = _muscle_state_step(c[C_MUS:C_MUS + 2 * _NM], w[W_STIM:W_STIM + _NM], w[_G_LMTU:_G_LMTU + _NM],
                             w[_G_VMTU:_G_VMTU + _NM], h, ic[I_SUBSTEPS])
    for i in range(2 * _NM):
        cn[C_MUS + i] = mus[i]
    # direction control's turn-rate filter DER_tau (proportional law with tau > 0; u = the world sensors' heading)
    if fc[F_HEAD_OFFSET] > 0.0 and fc[F_HEAD_LAW] > 0.5 and fc[F_HEAD_CINV] > 0.0:
        cn[C_HEAD] = fc[F_HEAD_A] * c[C_HEAD] + fc[F_HEAD_B] * c[C_WORLD + HEADING_SLOT]


# --------------------------------------------------------------------------------------
# the first run: half of the compilation in a second process
# --------------------------------------------------------------------------------------
_F1, _F1R = nbt.Array(nbt.float64, 1, "C"), nbt.Array(nbt.float64, 1, "C", readonly=True)
_F2, _F3, _I1 = nbt.Array(nbt.float64, 2, "C"), nbt.Array(nbt.float64, 3, "C"), nbt.Array(nbt.int64, 1, "C")
#: what a second process compiles into numba's disk cache while this one compiles :func:`fused_signals_into`:
#: three of the kernels that function calls last (its compilation reaches them after ~20 s and then
#: loads them from the cache), then :func:`fused_update_into` (first needed after the signals). The
#: argument types are those the Drake callbacks pass (the output and the discrete-state buffers writable,
#: the context's state read-only, port values copies; the same on Drake 1.51 and 1.58), the constants'
#: slices of ``cf``/``ci``; tests/test_fused.py checks that a walk compiles exactly these.
PARALLEL_COMPILE = (
    (leg_inverse_dynamics, (_F1, _F1R, nbt.int64, nbt.int64, _I1, _I1, _F3, _F2, _F2, _F3, _F2, _F1, _F2, _F3, _F1)),
    (distribute_forces, (_F1, _F2, nbt.int64)),
    (_delayed_stimulation, (_F1R, _I1, _F1, nbt.int64, _F1)),
    (fused_update_into, (_F1, nbt.float64, _F1R, _F1, _F1, _F1, _I1)),
)
_helper: subprocess.Popen | None = None
_helper_started = False


def compile_in_background() -> None:
    """Start the second process of :data:`PARALLEL_COMPILE` if :func:`fused_update_into` is not in
    numba's disk cache yet (the first run after an install or a kernel edit), at most once per
    process; :func:`wait_for_background_compile` joins it. Not in a worker process of a pool
    (its parent's workers compile side by side already), not on one core, not with
    ``WALKER_PARALLEL_COMPILE=0``. Anything unexpected leaves the compilation to this process."""
    global _helper, _helper_started
    if _helper_started:
        return
    _helper_started = True
    if (os.environ.get("WALKER_PARALLEL_COMPILE", "1") == "0" or (os.cpu_count() or 1) < 2
            or multiprocessing.parent_process() is not None):
        return
    kernel, sig = PARALLEL_COMPILE[-1]
    try:
        if kernel._cache.load_overload(sig, kernel.targetctx) is not None:
            return  # cached: nothing to compile
        if type(kernel._cache).__name__ == "NullCache":
            return  # no disk cache: a second process could not hand anything over
    except Exception:  # numba internals moved: compile here
        return
    env = dict(os.environ, WALKER_PARALLEL_COMPILE="0")
    root = str(Path(__file__).resolve().parents[1])  # this walker, whatever the child's sys.path
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        _helper = subprocess.Popen([sys.executable, "-c", "import walker.fused as f; f._compile_listed()"], env=env,
                                   stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return
    atexit.register(_stop_helper)


def _compile_listed() -> None:
    """The second process: compile :data:`PARALLEL_COMPILE` in order (numba saves each to the disk cache)."""
    for kernel, sig in PARALLEL_COMPILE:
        kernel.compile(sig)


def wait_for_background_compile() -> None:
    """Wait for the second process of :func:`compile_in_background` (if any): the kernels it
    compiled are then loaded from the disk cache instead of compiled again."""
    global _helper
    helper, _helper = _helper, None
    if helper is not None:
        try:
            helper.wait(timeout=1800)
        except subprocess.TimeoutExpired:
            helper.kill()
            helper.wait()


def _stop_helper() -> None:
    if _helper is not None and _helper.poll() is None:
        _helper.kill()  # this process ends before it needed the update kernel
        _helper.wait()


# --------------------------------------------------------------------------------------
# the Drake system
# --------------------------------------------------------------------------------------
class FusedController(LeafSystem):
    """The whole walking controller of :func:`walker.diagrams.build_walker` as one discrete block.

    Inputs: ``plant_state`` (nq + nv) and ``generalized_acceleration`` (nv, read by the update
    only: the planner's q̈). Output ``signals`` (:data:`SIGNAL_LAYOUT`, then the plant's
    generalized force, nv): every block output at the current state (:func:`fused_signals_into`),
    direct feedthrough from ``plant_state`` only. One discrete state group, the packed block
    states (:data:`STATE_LAYOUT`, the two stance ring buffers last), advanced every ``period``
    by :func:`fused_update_into`.

    The arguments are those of :func:`walker.diagrams.build_walker`; ``state_estimate_x0`` is
    the internal model's LPF state at t = 0 (16).
    """

    def __init__(self, body, period: float, *, muscle_substeps: int | None, force_distribution: str, params,
                 state_estimate_x0, step_duration: float, double_support: float, distribution_iterations: int | None = None,
                 obstacle_override=None, heading_offset: float = 0.0, heading_band: float = 0.0,
                 heading_target: float = 0.0, late_swing_horizon: float = 0.0, step_timing_min: float = 0.0,
                 step_timing_band: tuple[float, float] = (-0.03, 0.2), heading_law: str = "band", heading_gain: float = 0.0,
                 heading_rate_gain: float = 0.0, heading_rate_tau: float = 0.0, balance_frame_name: str = "hips",
                 balance_frame_tau: float = balance_frame.DEFAULT_FRAME_TAU,
                 balance_frame_max_yaw_deg: float = balance_frame.DEFAULT_MAX_YAW_DEG):
        super().__init__()
        if force_distribution not in FORCE_DISTRIBUTION_METHODS or FORCE_DISTRIBUTION_METHODS[force_distribution] is None:
            allowed = [k for k, v in FORCE_DISTRIBUTION_METHODS.items() if v is not None]
            raise ValueError(f"force_distribution = {force_distribution!r} is not available with controller = 'fused' "
                             f"(allowed: {', '.join(allowed)}; 'nnls' runs scipy: use controller = 'block_diagram')")
        compile_in_background()  # first run: half of the kernels compile in a second process meanwhile
        self.period = h = float(period)
        plant = body.plant
        nq, nv = plant.num_positions(), plant.num_velocities()
        self.num_plant_states, self.nv = nq + nv, nv
        # the blocks of the diagram, built (not added) only to read their constants
        fsm = GaitStateMachine(h, step_duration, double_support, step_timing_min, step_timing_band)  # checks the values
        balance = BalanceControl(h, params=params)
        reflex = StretchReflex(period=h)
        stance = {leg: DelayedStanceReflexes(leg, h, params) for leg in ("left", "right")}
        muscles = MuscleBank(period=h) if muscle_substeps is None else MuscleBank(period=h, substeps=muscle_substeps)
        ctrl_plant, ctrl = body_mod.make_controller_plant()
        inv_dyn = InverseDynamics(ctrl_plant, ctrl.q_joint_index, ctrl.v_joint_index, ctrl.trunk, R_WM)
        contact = ContactSensor(body)
        vest = Vestibular(body)
        lim = body_mod.joint_limits()
        self._muscles = muscles
        p = balance._p
        fc = np.zeros(N_FC)
        fc[F_H] = h
        a = lowpass_coefficient(STATE_ESTIMATE_TAU, h)
        fc[F_A_EST], fc[F_B_EST] = a, 1.0 - a
        a = lowpass_coefficient(RATE_TAU, h)
        fc[F_A_DER], fc[F_B_DER], fc[F_CINV_DER] = a, 1.0 - a, 1.0 / RATE_TAU
        a = lowpass_coefficient(SENSOR_TAU, h)
        fc[F_A_SEN], fc[F_B_SEN] = a, 1.0 - a
        fc[F_A_BAL] = balance._a
        fc[F_A_REFL], fc[F_REFL_TAU], fc[F_KL], fc[F_KV], fc[F_HH] = reflex._a, reflex.tau, reflex._Kl, reflex._Kv, reflex._h
        fc[F_DUR_EARLY], fc[F_DUR_LATE] = fsm.phase_durations
        fc[F_EARLY_SWING], fc[F_DOUBLE_SUPPORT] = fsm.early_swing_duration, fsm.double_support
        fc[F_FLOOR], fc[F_GROUND], fc[F_RADIUS] = FL_FV_FLOOR, contact._ground, contact.radius
        fc[F_LIM_K], fc[F_LIM_W] = lim.k, lim.w_max
        fc[F_FREEZE], fc[F_ACC_LIMIT] = FREEZE_BELOW, ACCEL_LIMIT
        heading = HeadingControl(heading_offset, heading_band, heading_target, law=heading_law, gain=heading_gain,
                                 rate_gain=heading_rate_gain, rate_tau=heading_rate_tau, period=h)  # checks the values
        fc[F_HEAD_OFFSET], fc[F_HEAD_BAND], fc[F_HEAD_DESIRED] = heading.offset, heading.band, heading.desired
        fc[F_HEAD_SIGN] = LEFT_TURN_LATERAL
        check_horizon(late_swing_horizon)
        fc[F_PLAN_HORIZON] = late_swing_horizon
        fc[F_TIMING_MIN], (fc[F_TIMING_LO], fc[F_TIMING_HI]) = fsm.timing_min, fsm.xcom_band
        fc[F_HEAD_LAW] = float(HEADING_LAWS.index(heading.law))
        fc[F_HEAD_KP], fc[F_HEAD_KD] = heading.gain, heading.rate_gain
        fc[F_HEAD_A], fc[F_HEAD_B], fc[F_HEAD_CINV] = heading.filter_a, 1.0 - heading.filter_a, heading.inv_tau
        fc[F_BFRAME_MODE] = balance_frame.frame_mode(balance_frame_name)
        fc[F_A_BFRAME] = lowpass_coefficient(balance_frame.check_frame_tau(balance_frame_tau), h)
        fc[F_BFRAME_MAX_YAW] = np.radians(balance_frame.check_max_yaw(balance_frame_max_yaw_deg))
        r = inv_dyn._rnea
        ic = np.zeros(N_IC, np.int64)
        ic[I_NQ], ic[I_NV] = nq, nv
        ic[I_ITER] = FORCE_DISTRIBUTION_METHODS[force_distribution] if distribution_iterations is None else int(distribution_iterations)
        if not 1 <= ic[I_ITER] <= 1000:
            raise ValueError(f"force distribution iterations = {distribution_iterations} is out of range: allowed [1, 1000]")
        ic[I_SUBSTEPS] = muscles.substeps
        ic[I_CIQ], ic[I_CIVX] = inv_dyn._iq, inv_dyn._nq + inv_dyn._iv
        ic[I_RIQ], ic[I_RIV] = r[0], r[1]
        self._backs = stance["left"].backs
        iq, iv, q_index, R_PF, p_PF, axes, R_MB, p_MB = body.chain_constants()
        (_, _, rqi, rqd, rR_PF, rp_PF, raxes, rR_MB, rp_MB, rmass, rcom, rI, ra_trunk) = r
        self._backs = stance["left"].backs
        floats = dict(fc=fc, R_PF=R_PF, p_PF=p_PF, axes=axes, R_MB=R_MB, p_MB=p_MB, R_MW=vest._R_MW, points=contact._points,
                      xc0=inv_dyn._x0, R_WM=inv_dyn._R_WM_np, rR_PF=rR_PF, rp_PF=rp_PF, raxes=raxes, rR_MB=rR_MB, rp_MB=rp_MB,
                      rmass=rmass, rcom=rcom, rI=rI, ra_trunk=ra_trunk, F_max=_MC.F_max, q_min=lim.q_min, q_max=lim.q_max,
                      p=p, inv_lopt_l=stance["left"]._inv_lopt, inv_lopt_r=stance["right"]._inv_lopt,
                      mus=[float(_MC.h), float(_MC.K_l)], obstacle=check_override(obstacle_override))
        ints = dict(ic=ic, qj=body.q_joint_index, vj=body.v_joint_index, q_index=q_index, cqi=inv_dyn._qi,
                    cxvi=inv_dyn._nq + inv_dyn._vi, cvi=inv_dyn._vi, rnea_qi=rqi, rnea_qd=rqd, backs=self._backs,
                    chain=[iq, iv])
        self._cf, self._ci = pack_constants(floats, ints)
        self._fsm = fsm
        self.stance_buffer_size = 1 + stance["left"].depth * ROW_SIZE
        self.state_size = C_STANCE + 2 * self.stance_buffer_size
        self.signal_size = W_GF + nv

        self.plant_state_port = self.DeclareVectorInputPort("plant_state", self.num_plant_states)
        self.generalized_acceleration_port = self.DeclareVectorInputPort("generalized_acceleration", nv)
        self._xd = self.DeclareDiscreteState(self.default_state(state_estimate_x0))
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._DoUpdate)
        self.signals_port = self.DeclareVectorOutputPort(
            "signals", BasicVector(self.signal_size), self._CalcSignals,
            prerequisites_of_calc={self.xd_ticket(), self.plant_state_port.ticket()},
        )

    # ---- state -------------------------------------------------------------------------------
    def default_state(self, state_estimate_x0) -> np.ndarray:
        """The blocks' default states (each block's own default), ``state_estimate`` at ``state_estimate_x0``."""
        c = np.zeros(self.state_size)
        c[C_EST:C_EST + 2 * _NJ] = state_estimate_x0
        c[C_BODY:C_BODY + N_BODY] = mat_file("init_sensor_body")
        c[C_WORLD:C_WORLD + N_WORLD] = mat_file("init_sensor_world")
        c[C_BAL:C_BAL + 2] = (float(mat_file("init_angle_sag")[0]), float(mat_file("init_angle_lat")[0]))
        c[C_PLAN + minjerk.I_PHASE] = -1.0
        c[C_MUS:C_MUS + 2 * _NM] = self._muscles._initial_state(mtu_lengths(initial_joint_angles()), None)
        c[C_HEAD] = initial_heading()  # the turn-rate filter at the initial heading (HeadingControl's default state)
        c[C_BFRAME:C_BFRAME + balance_frame.STATE_SIZE] = balance_frame.initial_state()
        return c

    def signals(self, plant_state, c) -> np.ndarray:
        """:func:`fused_signals_into` of plant state and controller state (plain-function form)."""
        out = np.empty(self.signal_size)
        c = np.array(c, float)
        c.setflags(write=False)  # the argument types of the Drake callback: one compiled signature
        fused_signals_into(out, np.array(plant_state, float), c, self._cf, self._ci)
        return out

    def set_initial_state(self, context, plant_state, *, q0, reflex_filters: str, udot_start: str = "zero") -> None:
        """What :meth:`walker.diagrams.WalkerDiagram.initialize` sets besides the plant: muscles with
        a just-slack tendon at ``q0``, stretch-reflex filters at (u0, l_ce(0), v_ce(0)) and the u̇
        filter at zero state or u0 (``udot_start``, :func:`walker.diagrams.reflex_udot_state0`)."""
        c = context.get_discrete_state(self._xd).get_value().copy()
        c[C_MUS:C_MUS + 2 * _NM] = self._muscles._initial_state(mtu_lengths(q0), None)
        w = self.signals(plant_state, c)
        if reflex_filters == "as_built":
            u0 = np.concatenate([mat_file("init_des_left"), mat_file("init_des_right")])
        elif reflex_filters == "settled":
            u0 = w[W_U:W_U + _NM]
        else:
            raise ValueError(f"reflex_filters must be 'as_built' or 'settled', got {reflex_filters!r}")
        n = _NM
        c[C_REFL:C_REFL + n] = u0
        c[C_REFL + n:C_REFL + 2 * n] = reflex_udot_state0(udot_start, u0)
        c[C_REFL + 2 * n:C_REFL + 3 * n] = w[_M_LCE:_M_LCE + n]
        c[C_REFL + 3 * n:C_REFL + 4 * n] = w[_M_VCE:_M_VCE + n]
        context.SetDiscreteState(self._xd, c)

    def state(self, context) -> np.ndarray:
        """The packed controller state (:data:`STATE_LAYOUT`) in ``context`` (a copy)."""
        return context.get_discrete_state(self._xd).get_value().copy()

    # ---- Drake callbacks ---------------------------------------------------------------------
    def _CalcSignals(self, context, output):
        fused_signals_into(output.get_mutable_value(), self.plant_state_port.Eval(context),
                           context.get_discrete_state(self._xd).get_value(), self._cf, self._ci)

    def _DoUpdate(self, context, discrete_state):
        if _helper is not None:  # first run: the update kernel is (being) compiled by the second process
            wait_for_background_compile()
        fused_update_into(discrete_state.get_mutable_vector(self._xd).get_mutable_value(), context.get_time(),
                          context.get_discrete_state(self._xd).get_value(), self.signals_port.Eval(context),
                          self.generalized_acceleration_port.Eval(context), self._cf, self._ci)


class LoggedRows:
    """A logger of part of a signal: rows ``[first, first + size)`` of a ``VectorLogSink`` (its ``FindLog(context)`` gives ``data()``,
    ``sample_times()``), so that a logger of several signals reads like one logger per signal."""

    def __init__(self, sink, first: int, size: int):
        self.sink, self.rows = sink, slice(first, first + size)

    def FindLog(self, context):  # noqa: N802 - Drake's name
        return LoggedRowsView(self.sink.FindLog(context), self.rows)


class LoggedRowsView:
    def __init__(self, log, rows):
        self._log, self._rows = log, rows

    def data(self):
        return self._log.data()[self._rows]

    def sample_times(self):
        return self._log.sample_times()

    def num_samples(self):
        return self._log.num_samples()


@dataclass
class FusedWalkerDiagram:
    """The fused walking diagram: plant + :class:`FusedController` (see :func:`build_fused_walker`);
    the handles of :class:`walker.diagrams.WalkerDiagram` that the studies use. ``diagram`` is None
    when added into a caller's builder; ``inputs`` as :class:`walker.diagrams.WalkerDiagram`'s
    (``applied_spatial_force`` when there is no push source)."""

    diagram: Diagram | None
    body: Body
    plant: MultibodyPlant
    controller: FusedController
    #: ``plant_state`` (a ``VectorLogSink``) and the controller signals of :data:`LOGGED` (:class:`LoggedRows`)
    loggers: dict[str, VectorLogSink | LoggedRows]
    period: float
    #: the :class:`walker.body.perturbation.PushPulse` on the trunk (``push=True``), else None
    push: PushPulse | None = None
    inputs: dict[str, InputPort] = field(default_factory=dict)
    #: the :class:`walker.body.obstacles.ObstacleContactMonitor` (with ``obstacles``), else None
    obstacle_monitor: ObstacleContactMonitor | None = None

    def initialize(self, context, *, reflex_filters: str = "as_built", forward_speed: float | None = None,
                   udot_start: str = "zero"):
        """The walking initial state of MODEL_SPEC §2.9, as :meth:`walker.diagrams.WalkerDiagram.initialize`."""
        pc = self.plant.GetMyMutableContextFromRoot(context)
        q0 = set_walking_initial_plant_state(self.body, pc, forward_speed)
        self.controller.set_initial_state(self.controller.GetMyMutableContextFromRoot(context),
                                          self.plant.GetPositionsAndVelocities(pc), q0=q0, reflex_filters=reflex_filters,
                                          udot_start=udot_start)


def build_fused_walker(*, period: float = 1e-3, contact_solver: str = body_mod.DEFAULT_CONTACT_SOLVER, muscle_substeps: int | None = None,
                       force_distribution: str = "as_built", params=None, log_period: float | None = None,
                       state_estimate_start: str = "as_built", step_duration: float | None = None,
                       double_support: float = 0.0, push: bool = False, ground: str = "half_space",
                       distribution_iterations: int | None = None, builder: DiagramBuilder | None = None,
                       obstacle_override=None, obstacles=(), heading_offset: float = 0.0, heading_band: float = 0.0,
                       heading_target: float = 0.0, late_swing_horizon: float = 0.0, step_timing_min: float = 0.0,
                       step_timing_band: tuple[float, float] = (-0.03, 0.2), heading_law: str = "band",
                       heading_gain: float = 0.0, heading_rate_gain: float = 0.0,
                       heading_rate_tau: float = 0.0, balance_frame: str = "hips",
                       balance_frame_tau: float = 1.0, balance_frame_max_yaw_deg: float = 20.0,
                       foot_friction: float | None = None) -> FusedWalkerDiagram:
    """The walking model of :func:`walker.diagrams.build_walker` (same arguments, same trajectories)
    with the controller as one :class:`FusedController`.

    Signal flow::

        plant.state ─────────────────────┬─► FusedController.signals ─► Demultiplexer ─┬─► plant.applied_generalized_force
        plant.generalized_acceleration ──┘                                             └─► contact, fsm_state, target, ... (logs)

    The loggers are those of :func:`walker.diagrams.build_walker` (``plant_state``, ``contact``,
    ``fsm_state``, ``target``, ``desired_acceleration``, ``stimulation``, ``muscle_force``,
    ``body_sensors``). The plant's ``applied_spatial_force`` input is left free, or, with ``push``,
    fed by a :class:`walker.body.perturbation.PushPulse` at the trunk COM (the diagram's ``push``).
    ``builder``: add into this caller's builder instead of building (``diagram`` None). The fused
    controller has no per-block ports: there is no ``log=`` of block outputs (use
    :func:`walker.diagrams.build_walker` for those), its logged signals are :data:`LOGGED`.
    ``obstacle_override`` and ``obstacles`` as in :func:`walker.diagrams.build_walker` (the override
    is a constant of the compiled kernel, :func:`walker.supraspinal.obstacle.apply_override`), and so
    are the direction control's ``heading_*`` (constants of the kernel; the proportional law's
    turn-rate filter is the state ``heading_filter``).
    """
    check_contact_solver(contact_solver)
    x0 = state_estimate_initial(state_estimate_start)
    own = builder is None
    if own:
        builder = DiagramBuilder()
    body = body_mod.add_body(builder, time_step=period, fixed_trunk=False, ground=True, contact_approximation=contact_solver,
                             ground_shape=ground, obstacles=obstacles, foot_friction=foot_friction)
    plant = body.plant
    ctrl = builder.AddNamedSystem("controller", FusedController(
        body, period, muscle_substeps=muscle_substeps, force_distribution=force_distribution, params=params,
        state_estimate_x0=x0, step_duration=STEP_DURATION if step_duration is None else step_duration,
        double_support=double_support, distribution_iterations=distribution_iterations,
        obstacle_override=obstacle_override, heading_offset=heading_offset, heading_band=heading_band,
        heading_target=heading_target, late_swing_horizon=late_swing_horizon, step_timing_min=step_timing_min,
        step_timing_band=step_timing_band, heading_law=heading_law, heading_gain=heading_gain,
        heading_rate_gain=heading_rate_gain, heading_rate_tau=heading_rate_tau, balance_frame_name=balance_frame,
        balance_frame_tau=balance_frame_tau, balance_frame_max_yaw_deg=balance_frame_max_yaw_deg))
    builder.Connect(plant.get_state_output_port(), ctrl.plant_state_port)
    builder.Connect(plant.get_generalized_acceleration_output_port(), ctrl.generalized_acceleration_port)
    # C++ split: [logged signals, other block outputs, generalized force]; ONE logger for all the logged
    # signals (each logger is a publish event per sample), read back per name by LoggedRows
    n_log = SIGNAL_LAYOUT[LOGGED[-1]][0] + SIGNAL_LAYOUT[LOGGED[-1]][1]
    assert all(SIGNAL_LAYOUT[k][0] + SIGNAL_LAYOUT[k][1] <= n_log for k in LOGGED)
    split = builder.AddNamedSystem("controller_signals", Demultiplexer([n_log, W_GF - n_log, ctrl.nv]))
    builder.Connect(ctrl.signals_port, split.get_input_port())
    builder.Connect(split.get_output_port(2), plant.get_applied_generalized_force_input_port())
    lp = period if log_period is None else log_period
    plant_log = LogVectorOutput(plant.get_state_output_port(), builder, lp)
    plant_log.set_name("log_plant_state")
    signal_log = LogVectorOutput(split.get_output_port(0), builder, lp)
    signal_log.set_name("log_controller_signals")
    loggers = {"plant_state": plant_log}
    for name in LOGGED:
        o, n = SIGNAL_LAYOUT[name]
        loggers[name] = LoggedRows(signal_log, o, n)
    pulse = None
    if push:
        pulse = builder.AddNamedSystem("push", PushPulse(body.trunk.index(), period))
        builder.Connect(pulse.GetOutputPort("spatial_force"), plant.get_applied_spatial_force_input_port())
    monitor = add_obstacle_monitor(builder, body, period) if obstacles else None
    diagram, inputs = finish_diagram(builder, own, "walker_fused", None if push else plant.get_applied_spatial_force_input_port(),
                                     None)
    return FusedWalkerDiagram(diagram, body, plant, ctrl, loggers, period, pulse, inputs, monitor)
