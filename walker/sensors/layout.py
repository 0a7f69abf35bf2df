"""The named sensor vectors of MODEL_SPEC §2.10, defined once.

The vestibular system (:mod:`walker.sensors.vestibular`) writes, and the balance control
(:mod:`walker.supraspinal.balance`) and the stance reflexes
(:mod:`walker.spinal.stance_reflexes`) read, two filtered vectors:

* ``body_sensors`` (13, heading frame, §2.10): ``d_L`` (3) and ``d_R`` (3), trunk COM minus
  the left / right ankle [m]; ``v_h`` (3), trunk COM velocity [m/s]; ``TrunkRot_sag``,
  ``TrunkRot_lat`` [rad] (pitch, negative = forward lean; roll, positive = right hip lower);
  ``TrunkRotVel_sag``, ``TrunkRotVel_lat`` [rad/s] (DER_0.015 of the two angles);
* ``world_sensors`` (12, model axes): trunk COM position ``p_T`` (3), velocity ``v_T`` (3),
  angular velocity ``ω_T`` (3), intrinsic X-Y-Z Euler angles (3).

:data:`BodySensors` / :data:`WorldSensors` are Drake ``namedview`` s of them
(``BodySensors(v).TrunkRot_sag`` reads a slot by name); the integer slot constants below are
the same layout as compile-time constants for the numba kernels.
"""
from __future__ import annotations

from pydrake.common.containers import namedview

#: slot names of the 13-vector body-frame sensors (§2.10), in order
BODY_SENSOR_NAMES = ("d_L_x", "d_L_y", "d_L_z", "d_R_x", "d_R_y", "d_R_z", "v_h_x", "v_h_y", "v_h_z",
                     "TrunkRot_sag", "TrunkRot_lat", "TrunkRotVel_sag", "TrunkRotVel_lat")
#: slot names of the 12-vector world sensors (§2.10), in order
WORLD_SENSOR_NAMES = ("p_T_x", "p_T_y", "p_T_z", "v_T_x", "v_T_y", "v_T_z", "w_T_x", "w_T_y", "w_T_z",
                      "euler_x", "euler_y", "euler_z")
BodySensors = namedview("BodySensors", BODY_SENSOR_NAMES)
WorldSensors = namedview("WorldSensors", WORLD_SENSOR_NAMES)

N_BODY = len(BODY_SENSOR_NAMES)  # 13
N_WORLD = len(WORLD_SENSOR_NAMES)  # 12
#: the vestibular block's raw body vector: the first 11 slots (the two rates exist only filtered)
N_BODY_RAW = BODY_SENSOR_NAMES.index("TrunkRotVel_sag")  # 11

#: first slot of d_L (3), d_R (3), v_h (3)
D_LEFT, D_RIGHT, V_HEADING = (BODY_SENSOR_NAMES.index(n) for n in ("d_L_x", "d_R_x", "v_h_x"))
TRUNK_ROT_SAG, TRUNK_ROT_LAT, TRUNK_ROT_VEL_SAG, TRUNK_ROT_VEL_LAT = (
    BODY_SENSOR_NAMES.index(n) for n in ("TrunkRot_sag", "TrunkRot_lat", "TrunkRotVel_sag", "TrunkRotVel_lat"))
