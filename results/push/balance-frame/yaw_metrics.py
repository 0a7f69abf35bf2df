"""Stance-foot yaw and heading-frame error of pushed trials (the logs diagnose.py writes).

usage (from the repository root):
    python results/push/balance-frame/yaw_metrics.py OUT.npz [OUT2.npz ...]
OUT.npz is the ``.npz`` of ``results/push/drake-1.51-sap/diagnose.py OUT.json ...`` (1-ms logs of each trial,
t = 0 at the walk-up's start of the trial, i.e. the onset). Per trial (Drake world, yaw about +z, positive = left):

* ``foot_yaw_max_deg``: the largest yaw change of a foot within one ground contact (max − min while its
  contact flag is on), over the contacts that start after the onset;
* ``trunk_yaw_rate_max``: max |ω_z| of the trunk [rad/s];
* ``frame_error_max_deg``: max |ψ_hips − ψ_travel|, ψ_hips the heading of the hip line's forward axis
  (MODEL_SPEC §2.10), ψ_travel the direction of the 1-s low-pass-filtered trunk-COM velocity;
* ``fictitious_vz_max``: max |v sin(ψ_hips − ψ_travel)| [m/s], the lateral velocity the hips' frame
  shows on top of the travel frame's;
* ``heading_change_deg``: ψ_travel at the end minus at the onset.
"""
import math
import sys

import numpy as np
from pydrake.math import RollPitchYaw

from walker.body.plant import add_body
from walker.model.params import LEGS
from pydrake.systems.framework import DiagramBuilder


def _plant():
    b = DiagramBuilder()
    body = add_body(b, time_step=1e-3, fixed_trunk=False, ground=True)
    return body


def metrics(t, x, c, body, tau=1.0):
    plant = body.plant
    pc = plant.CreateDefaultContext()
    feet = [plant.GetBodyByName(f"{leg}_foot") for leg in LEGS]
    n = len(t)
    fy = np.empty((n, 2))
    psi_h = np.empty(n)
    v = np.empty((n, 2))
    wz = np.empty(n)
    for i in range(n):
        plant.SetPositionsAndVelocities(pc, x[i])
        for k, f in enumerate(feet):
            fy[i, k] = RollPitchYaw(plant.EvalBodyPoseInWorld(pc, f).rotation()).yaw_angle()
        pL, pR = (fr.CalcPoseInWorld(pc).translation() for fr in (body.thigh_frames[l] for l in LEGS))
        d = pR - pL
        psi_h[i] = math.atan2(d[0], -d[1])
        V = plant.EvalBodySpatialVelocityInWorld(pc, body.trunk)
        v[i] = V.translational()[:2]
        wz[i] = V.rotational()[2]
    fy = np.unwrap(fy, axis=0)
    h = t[1] - t[0]
    a = math.exp(-h / tau)
    f = np.empty_like(v)
    f[0] = v[0]
    for i in range(1, n):
        f[i] = a * f[i - 1] + (1 - a) * v[i]
    psi_v = np.arctan2(f[:, 1], f[:, 0])
    err = np.angle(np.exp(1j * (psi_h - psi_v)))
    speed = np.hypot(v[:, 0], v[:, 1])
    per_contact = []
    for k in range(2):
        on = c[:, k] > 0.5
        edges = np.flatnonzero(np.diff(on.astype(int)))
        starts = [0] + list(edges + 1)
        for s, e in zip(starts, list(edges + 1) + [n]):
            if on[s] and e - s > 20:
                per_contact.append((t[s] - t[0], LEGS[k], math.degrees(fy[s:e, k].max() - fy[s:e, k].min())))
    return {
        "foot_yaw_max_deg": round(max([p[2] for p in per_contact if p[0] > 0.05] or [0.0]), 1),
        "foot_yaw_per_contact_deg": [(round(a_, 2), l, round(y, 1)) for a_, l, y in per_contact],
        "trunk_yaw_rate_max": round(float(np.abs(wz).max()), 2),
        "frame_error_max_deg": round(math.degrees(float(np.abs(err).max())), 1),
        "fictitious_vz_max": round(float(np.abs(speed * np.sin(err)).max()), 2),
        "heading_change_deg": round(math.degrees(float(np.unwrap(psi_v)[-1] - psi_v[0])), 1),
        "duration_s": round(float(t[-1] - t[0]), 2),
    }


if __name__ == "__main__":
    body = _plant()
    for path in sys.argv[1:]:
        z = np.load(path)
        keys = sorted({k.split("|")[0] for k in z.files})
        for key in keys:
            m = metrics(z[key + "|t"], z[key + "|x"], z[key + "|c"], body)
            pc = m.pop("foot_yaw_per_contact_deg")
            print(path, key, m)
            print("    per contact (t, leg, deg):", [p for p in pc if p[0] > -0.01][:12])
