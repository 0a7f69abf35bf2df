"""Minimum-stimulation force distribution (an option beyond the authors' model, issue 11).

The as-built distribution (MODEL_SPEC §6.6) splits the desired torques over the muscles with the
plain pseudo-inverse of the moment-arm matrix, as if every muscle could make any force. The
inverse muscle model then needs the stimulation ``S̃ = F̃ / (F_max f_l f_v)`` (§6.7) — huge for a
muscle whose force-length or force-velocity factor is small, and useless for one whose tendon is
slack (f_v = 0: GAS in stretched-knee, dorsiflexed postures), where the other muscles then never
get the torque that muscle cannot make.

Weighting the pseudo-inverse by each muscle's capacity ``c = F_max · max(f_l, ε) · max(f_v, ε)``
(ε = 5·10⁻⁵, the inverse model's floor) gives, for each application, the forces of least total
squared stimulation:

.. math::

    \\min_F \\sum_k (F_k / c_k)^2 \\;\\text{s.t.}\\; R F = \\tau
    \\;\\Rightarrow\\; F = W R^T (R W R^T)^{-1} \\tau, \\quad W = \\mathrm{diag}(c^2)

and the same positive iteration as as built (``F(k+1) = P_W (R min(F(k), 0))``, sum of the
positive parts). A slack-tendon muscle gets weight ~ε² and drops out by itself, with no
per-study list of excluded muscles.
"""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from ..model.params import N_JOINTS, N_JOINTS_LEG, N_MUSCLES, N_MUSCLES_LEG, muscle_constants
from .internal_model import FL_FV_FLOOR, distribute_forces

_F_MAX = np.asarray(muscle_constants().F_max, float)
#: smallest relative weight (a capacity ratio of 1e-3)
WEIGHT_FLOOR = 1e-6


def distribute_forces_weighted(tau8, R, w, iterations):
    """Iterative positive pseudo-inverse with weights ``w`` (22): ``P_W = W Rᵀ (R W Rᵀ)⁻¹``.

    The as-built kernel :func:`walker.supraspinal.internal_model.distribute_forces` on the
    scaled matrix ``R' = R W^½`` (so ``R' R'ᵀ = R W Rᵀ``), scaled back by ``W^½``: each
    application's ``W^½ P' = P_W`` and ``R' min(F', 0) = R min(W^½ F', 0)``, so the iteration is the
    weighted one. ``w = 1`` is the as-built distribution exactly.
    """
    s = np.sqrt(np.asarray(w, float))
    return s * distribute_forces(tau8, np.asarray(R, float) * s, iterations)


def capacity_weights(f_l, f_v) -> np.ndarray:
    """``W = (F_max · max(f_l, ε) · max(f_v, ε))²`` normalised to max 1, floored at :data:`WEIGHT_FLOOR` (22)."""
    c = _F_MAX * np.maximum(np.asarray(f_l, float), FL_FV_FLOOR) * np.maximum(np.asarray(f_v, float), FL_FV_FLOOR)
    w = c * c
    # relative floor 1e-6 (capacity ratio 1e-3) keeps R W Rᵀ well conditioned when both muscles of a joint are weak
    return np.maximum(w / w.max(), WEIGHT_FLOOR)


class MinimumStimulationDistribution(LeafSystem):
    """Force distribution weighted by muscle capacity (see the module docstring).

    Inputs ``joint_torque`` (8), ``moment_arms`` (176, row-major), ``force_length`` (22),
    ``force_velocity`` (22) — the plant muscles' current f_l, f_v, as the inverse muscle model
    reads them. Output ``muscle_force`` (22, N). Direct feedthrough, stateless.
    """

    def __init__(self, iterations: int = 15):
        super().__init__()
        if not 1 <= int(iterations) <= 1000:
            raise ValueError(f"force distribution iterations = {iterations} is out of range: allowed [1, 1000]")
        self._iterations = int(iterations)
        self.joint_torque_port = self.DeclareVectorInputPort("joint_torque", N_JOINTS)
        self.moment_arms_port = self.DeclareVectorInputPort("moment_arms", N_JOINTS * N_MUSCLES)
        self.force_length_port = self.DeclareVectorInputPort("force_length", N_MUSCLES)
        self.force_velocity_port = self.DeclareVectorInputPort("force_velocity", N_MUSCLES)
        self.muscle_force_port = self.DeclareVectorOutputPort("muscle_force", N_MUSCLES, self._CalcForce)

    @property
    def iterations(self) -> int:
        return self._iterations

    def forces(self, tau8, R, f_l, f_v) -> np.ndarray:
        return distribute_forces_weighted(np.asarray(tau8, float), np.asarray(R, float), capacity_weights(f_l, f_v),
                                          self._iterations)

    def _CalcForce(self, context, output):
        R = self.moment_arms_port.Eval(context).reshape(N_JOINTS, N_MUSCLES)
        output.SetFromVector(self.forces(self.joint_torque_port.Eval(context), R, self.force_length_port.Eval(context),
                                         self.force_velocity_port.Eval(context)))
