"""Diagnosis of pushed walks (diagnosis.md): per-step numbers of a 0-N trial and pushed trials at one onset.

usage (from the repository root):
    python results/push/drake-1.51-sap/diagnose.py OUT.json ONSET SURVIVE_S [DIRECTION:FORCE ...] [KEY=VALUE ...]
e.g. ``... diagnose.py runs/diag.json 0 5 lateral:100 lateral:150 forward:100`` (the run of diagnosis.md).
Writes OUT.json (per heel strike: step time, d_S, v, MoS, hip roll target/reached, hip yaw; FSM
transitions) and OUT.npz (the 1-ms logs); prints the trunk and foot yaw every 50 ms.
"""
import json, math, sys
import numpy as np
from walker.studies.push import PushScenario, PushTrials
from walker.studies.walking import load_params_file
from walker.model.scenario import load_scenario
from walker.model.params import LEGS
from walker.studies.gait_analysis import heel_strike_indices
from walker.sensors.layout import BODY_SENSOR_NAMES as BS

args = sys.argv[1:]
sets = [a.split("=", 1)[0] + "=" + a.split("=", 1)[1] for a in args if "=" in a]
args = [a for a in args if "=" not in a]
out_path, onset, survive = args[0], int(args[1]), float(args[2])
trials = [(a.split(":")[0], float(a.split(":")[1])) for a in args[3:]]
ov = [("walk." + k, float(v)) for k, v in load_params_file("drake").items()] + [("survive_s", survive)] + sets
scn = load_scenario(PushScenario, None, ov)
pt = PushTrials(scn)
body = pt.wd.body
qi = np.asarray(body.q_joint_index)
nq = pt.wd.plant.num_positions()
p = None
from walker.model.params import reflex_parameters
from walker.studies.walking import params_vector
p = params_vector(scn.walk.params)
G = 9.81
w0 = math.sqrt(G / 1.0)
bi = {n: i for i, n in enumerate(BS)}


def analyse(r):
    lg = pt.wd.loggers
    ctx = pt.ctx
    t = lg["plant_state"].FindLog(ctx).sample_times().copy()
    x = lg["plant_state"].FindLog(ctx).data().T.copy()
    c = lg["contact"].FindLog(ctx).data().T.copy()
    fsm = lg["fsm_state"].FindLog(ctx).data().T.copy()[:, 0]
    tg = lg["target"].FindLog(ctx).data().T.copy()
    bs = lg["body_sensors"].FindLog(ctx).data().T.copy()
    stim = lg["stimulation"].FindLog(ctx).data().T.copy()
    dacc = lg["desired_acceleration"].FindLog(ctx).data().T.copy()
    q = x[:, qi]
    on = pt.onsets[onset]
    t0 = on.time_s
    # FSM transitions
    ev = []
    for k in range(1, len(fsm)):
        if fsm[k] != fsm[k - 1]:
            ev.append((t[k], int(fsm[k - 1]), int(fsm[k])))
    strikes = []
    for k, leg in enumerate(LEGS):
        for i in heel_strike_indices(c[:, k], scn.walk.log_period_s):
            strikes.append((int(i), leg))
    strikes.sort()
    # heading angle from the body sensors? use hip line from kinematics
    pc = pt.wd.plant.CreateDefaultContext()
    rows = []
    prev_t = t0
    for i, leg in strikes:
        if t[i] <= t0 + 1e-6:
            continue
        # at heel strike of `leg` (new stance), the swing leg was `leg` just before
        j = max(i - 1, 0)
        L = LEGS.index(leg)
        dS = bs[j, [bi["d_L_x"], bi["d_L_y"], bi["d_L_z"]] if leg == "left" else [bi["d_R_x"], bi["d_R_y"], bi["d_R_z"]]]
        v = bs[j, bi["v_h_x"]:bi["v_h_x"] + 3]
        # margin of stability along z (right +): foot outward of XcoM. For the right foot: ankle_z - XcoM_z = -dS_z - v_z/w0;
        # for the left foot (at -z): XcoM_z - ankle_z = dS_z + v_z/w0
        mos_lat = (-dS[2] - v[2] / w0) if leg == "right" else (dS[2] + v[2] / w0)
        mos_fwd = -dS[0] - v[0] / w0  # foot ahead of the sagittal XcoM (>0: ahead)
        # hip roll of the swing (striking) leg: target vs actual
        first = 4 * L
        hr_t = tg[j, first + 1]
        hr_q = q[j, first + 1]
        hp_t, hp_q = tg[j, first], q[j, first]
        # heading: hip line in world
        pt.wd.plant.SetPositionsAndVelocities(pc, x[j])
        kin = body.forward_kinematics(pc)
        hL, hR = kin.p_hip[0], kin.p_hip[1]
        d = hR - hL
        # model axes x forward, z right: heading angle of x_h = y × z_h
        yaw = math.degrees(math.atan2(-d[0], d[2]))  # 0 when the hip line is along +z
        rows.append({
            "t_after_onset": round(float(t[i] - t0), 3), "leg": leg, "dt_step": round(float(t[i] - prev_t), 3),
            "dS_x": round(float(dS[0]), 3), "dS_z": round(float(dS[2]), 3), "v_x": round(float(v[0]), 3), "v_z": round(float(v[2]), 3),
            "MoS_lat": round(float(mos_lat), 3), "MoS_fwd": round(float(mos_fwd), 3),
            "hip_roll_target": round(float(hr_t), 3), "hip_roll_q": round(float(hr_q), 3),
            "hip_pitch_target": round(float(hp_t), 3), "hip_pitch_q": round(float(hp_q), 3),
            "trunk_pitch": round(float(bs[j, bi["TrunkRot_sag"]]), 3), "trunk_roll": round(float(bs[j, bi["TrunkRot_lat"]]), 3),
            "hip_yaw_deg": round(yaw, 1),
        })
        prev_t = t[i]
    return {"trial": {k: v for k, v in r.items() if k != "trace"}, "steps": rows,
            "fsm": [(round(a - t0, 3), b, cc) for a, b, cc in ev]}, (t, x, c, fsm, tg, bs, stim, dacc)


res = {}
raw = {}
for d, f in [("lateral", 0.0)] + trials:
    r = pt.trial(onset, d, f, trace=False)
    key = f"{d}:{f:g}"
    res[key], raw[key] = analyse(r)
    print(key, r["survived"], r["fall_after_onset_s"], r["fall_reason"], flush=True)
    for s in res[key]["steps"]:
        print("  ", s, flush=True)
json.dump(res, open(out_path, "w"), indent=1)
np.savez_compressed(out_path.replace(".json", ".npz"), **{k + "|" + n: a for k, v in raw.items()
                    for n, a in zip(("t", "x", "c", "fsm", "tg", "bs", "stim", "dacc"), v)})


# trunk and foot yaw (Drake world, z up) every 50 ms: the stance foot pivoting on the ground
from pydrake.math import RollPitchYaw
plant = pt.wd.plant
pcy = plant.CreateDefaultContext()
feet = [plant.GetBodyByName(f"{leg}_foot") for leg in LEGS]
for key, (t, x, c, *_rest) in raw.items():
    print("== yaw", key)
    for i in range(0, len(t), 50):
        plant.SetPositionsAndVelocities(pcy, x[i])
        yaw = lambda b: math.degrees(RollPitchYaw(plant.EvalBodyPoseInWorld(pcy, b).rotation()).yaw_angle())
        wz = plant.EvalBodySpatialVelocityInWorld(pcy, pt.wd.body.trunk).rotational()[2]
        print(f"{t[i] - t[0]:5.2f} s  trunk {yaw(pt.wd.body.trunk):6.1f}  feet L/R " + " ".join(f"{yaw(b):6.1f}" for b in feet)
              + f"  contact {c[i].astype(int)}  trunk yaw rate {wz:5.2f} rad/s")
