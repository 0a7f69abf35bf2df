"""CMA-ES tuning: the paper's cost, the parameter space, checkpoint/resume, faults, Dask, CLI."""
import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

from dataclasses import replace

import numpy as np
import pytest

from walker import cli
from walker.model.scenario import load_scenario
from walker.studies.walking import WalkResult
from walker.tuning.objectives import (C0, MARKERS, OBJECTIVES, ReachObjective, WalkingObjective, WalkingCost, d_steady,
                                     mean_stride, paper_cost)
from walker.tuning.run import ParameterSpace, TuningError, read_evaluations, tune

from .tuning_objectives import QUADRATIC, QUADRATIC_OPTIMUM, QuadraticObjective, QuadraticScenario

ROOT = Path(__file__).resolve().parents[1]


def _walk(n: int, rel_step=None, stride=1.3):
    """(n, 7, 3) markers at n left heel strikes: a fixed posture (plus ``rel_step`` per strike
    relative to Ball_R) carried forward by one stride each time."""
    rng = np.random.default_rng(0)
    posture = rng.normal(size=(len(MARKERS), 3))
    posture[0] = 0.0
    rel = np.zeros((len(MARKERS), 3)) if rel_step is None else np.asarray(rel_step, float)
    return np.array([posture + k * rel + [k * stride, 0.0, 0.1 * k] for k in range(n)])


# ------------------------------------------------------------------ the paper's cost
def test_d_steady_is_zero_for_a_periodic_gait_and_closed_form_for_a_drift():
    assert d_steady(_walk(6)) == pytest.approx(0.0, abs=1e-12)
    v = np.zeros((7, 3))
    v[3] = [0.01, -0.02, 0.0]  # trunk COM drifts by (1, -2, 0) cm per stride relative to Ball_R
    v[6] = [0.0, 0.0, 0.005]
    np.testing.assert_allclose(d_steady(_walk(6, v)), 3 * (0.01 + 0.02 + 0.005), rtol=1e-12)  # eq. 23: 3 intervals
    np.testing.assert_allclose(d_steady(_walk(6, v), norm="euclidean"), 3 * (np.hypot(0.01, 0.02) + 0.005), rtol=1e-12)
    np.testing.assert_allclose(d_steady(_walk(3, v)), 2 * 0.035, rtol=1e-12)  # only two intervals exist
    np.testing.assert_allclose(d_steady(_walk(6, v), intervals=5), 5 * 0.035, rtol=1e-12)
    # a drift of Ball_R itself moves every other marker relative to it
    w = np.zeros((7, 3))
    w[0] = [0.0, 0.01, 0.0]
    np.testing.assert_allclose(d_steady(_walk(6, w)), 3 * 6 * 0.01, rtol=1e-12)
    assert d_steady(_walk(1)) == 0.0
    with pytest.raises(ValueError, match=r"\(k, 7, 3\)"):
        d_steady(np.zeros((4, 6, 3)))


def test_paper_cost_fall_versus_steady_walking():
    v = np.zeros((7, 3))
    v[3] = [0.01, 0.0, 0.0]
    assert paper_cost(True, 3.5, _walk(2)) == 2 * C0 - 3.5
    assert paper_cost(False, 30.0, _walk(8)) == pytest.approx(C0)
    assert paper_cost(False, 30.0, _walk(8, v)) == pytest.approx(C0 + 0.03)
    # fewer left heel strikes than eq. 23 needs: each missing interval costs missing_interval_m
    assert paper_cost(False, 3.0, _walk(2, v)) == pytest.approx(C0 + 0.01 + 2 * 50.0)
    assert paper_cost(False, 0.0, np.zeros((0, 7, 3))) == pytest.approx(C0 + 3 * 50.0)
    assert paper_cost(False, 3.0, _walk(2, v), missing_interval_m=0.0) == pytest.approx(C0 + 0.01)
    # every fall ranks behind every gait, even one whose last state had diverged to an absurd distance
    assert paper_cost(True, 50.0, _walk(0)) > paper_cost(False, 0.0, np.zeros((0, 7, 3)))
    assert paper_cost(True, 2.3e30, _walk(0)) == pytest.approx(2 * C0 - 0.999 * C0)
    assert paper_cost(True, float("nan"), _walk(0)) == 2 * C0


def test_walking_objective_cost_of_a_simulate_walk_result():
    obj = WalkingObjective()
    v = np.zeros((7, 3))
    v[5] = [0.02, 0.0, 0.0]
    steady = WalkResult(fell=False, fall_time_s=None, distance_m=24.0, markers_at_left_heel_strikes=_walk(10, v))
    r = obj.cost_of(steady)
    assert (r.cost, r.fell, r.fall_time) == (pytest.approx(C0 + 0.06), False, None)
    assert r.info["d_steady_m"] == pytest.approx(0.06)
    fell = WalkResult(fell=True, fall_time_s=6.7, distance_m=5.0, markers_at_left_heel_strikes=_walk(3))
    r = obj.cost_of(fell)
    assert (r.cost, r.fell, r.fall_time) == (2 * C0 - 5.0, True, 6.7)
    # optional terms, non-fall branch only
    obj = WalkingObjective(WalkingCost(speed_weight=10.0, target_speed_m_s=1.2, effort_weight=2.0))
    r = obj.cost_of(replace(steady, duration_s=20.0, stimulation=np.full((50, 22), 0.5)))
    assert r.cost == pytest.approx(C0 + 0.06 + 10.0 * (1.2 - 1.2) ** 2 + 2.0 * 0.25)
    assert obj.cost_of(fell).cost == 2 * C0 - 5.0
    with pytest.raises(KeyError, match="duration_s"):
        obj.cost_of(steady)
    # tracking: a model that walks exactly the human mean stride has zero error, for each reference
    # (fukuchi2018: the four left-leg joints; myoassist: hip pitch, knee, ankle)
    from walker.studies.human_reference import human_reference

    for name, cols in (("fukuchi2018", [0, 1, 2, 3]), ("myoassist", [0, 2, 3])):
        ref = human_reference(name)
        assert ref.q_columns() == cols
        g = ref.geyer_stride()
        t = np.arange(0, 4.0, 0.001)
        phase = (t % 1.0) * 100
        q = np.zeros((len(t), 8))
        for k, j in enumerate(cols):
            q[:, j] = np.interp(phase, np.arange(101), np.append(g[:, k], g[0, k]))
        stride = mean_stride(t, q[:, cols], [0.0, 1.0, 2.0, 3.0], strides=3)
        np.testing.assert_allclose(stride, g, atol=1e-9)
        obj = WalkingObjective(WalkingCost(tracking_weight=100.0, human_reference=name))
        r = obj.cost_of(replace(steady, t=t, plant_state=q, q_joint_index=np.arange(8), left_heel_strike_times_s=[0.0, 1.0, 2.0, 3.0]))
        assert r.info["tracking_rmse_rad"] < 1e-9 and r.cost == pytest.approx(C0 + 0.06)
        r = obj.cost_of(replace(steady, t=t, plant_state=q + 0.1, q_joint_index=np.arange(8),
                                left_heel_strike_times_s=[0.0, 1.0, 2.0, 3.0]))
        assert r.info["tracking_rmse_rad"] == pytest.approx(0.1) and r.cost == pytest.approx(C0 + 0.06 + 10.0)


# ------------------------------------------------------------------ parameter space
def test_gait_term_and_several_starts(monkeypatch):
    """gait: z-scores of cadence and stance fraction against the human means and SDs
    (114.7 ± 5.6 steps/min, 0.603 ± 0.011); several starts: mean cost, fell if any fell."""
    from walker.studies import walking as W
    from walker.tuning.objectives import GAIT_MISSING_Z, EvalResult, combine_starts

    v = np.zeros((7, 3))
    steady = WalkResult(fell=False, fall_time_s=None, distance_m=24.0, markers_at_left_heel_strikes=_walk(10, v),
                        duration_s=20.0)
    measured = {"cadence_steps_per_min": 126.0, "stance_fraction": 0.58}
    monkeypatch.setattr(W, "analyse_gait", lambda res, after: dict(measured))
    obj = WalkingObjective(WalkingCost(gait_weight=0.5))
    r = obj.cost_of(steady)
    z = ((126.0 - 114.7) / 5.6, (0.58 - 0.603) / 0.011)
    assert r.info["gait_z"] == pytest.approx(list(z))
    assert r.cost == pytest.approx(C0 + 0.5 * (z[0] ** 2 + z[1] ** 2))
    measured["stance_fraction"] = None  # too few steps to measure
    assert obj.cost_of(steady).cost == pytest.approx(C0 + 0.5 * (z[0] ** 2 + GAIT_MISSING_Z ** 2))
    walked, fell = EvalResult(C0 + 1.0, info={"d_steady_m": 1.0}), EvalResult(2 * C0 - 4.0, fell=True, fall_time=3.5)
    both = combine_starts([1.2, 1.4], [walked, fell])
    assert both.cost == pytest.approx((C0 + 1.0 + 2 * C0 - 4.0) / 2) and both.fell and both.fall_time == 3.5
    assert [s["initial_speed_m_s"] for s in both.info["starts"]] == [1.2, 1.4]
    assert not combine_starts([1.3], [walked]).fell
    # end speed: the trunk COM over the last left stride, 1.1 m in 1.0 s
    m = _walk(4, v)
    m[-1, 3] = m[-2, 3] + [1.1, 0.0, 0.0]
    r = WalkingObjective(WalkingCost(end_speed_weight=20.0, target_speed_m_s=1.3)).cost_of(
        replace(steady, markers_at_left_heel_strikes=m, left_heel_strike_times_s=[0.0, 1.0, 2.0, 3.0]))
    assert r.info["end_speed_m_s"] == pytest.approx(1.1)
    assert r.info["end_speed_term"] == pytest.approx(20.0 * 0.2 ** 2)


def test_parameter_space_names_groups_bounds_and_errors():
    obj = QuadraticObjective()
    base = QuadraticScenario()
    sp = ParameterSpace.resolve(obj, base, ["y", "x.a"], {"x.a": (-1.0, 3.0)})
    assert sp.names == ["y.a", "y.b", "x.a"]
    assert [(p.lo, p.hi) for p in sp.parameters] == [(-5.0, 5.0), (-5.0, 5.0), (-1.0, 3.0)]
    np.testing.assert_allclose(sp.z0, [0.5, 0.5, 0.25])
    s = sp.scenario([1.0, 0.0, 0.5])
    assert (s.y.a, s.y.b, s.x.a, s.x.b) == (5.0, -5.0, 1.0, 0.0) and base.y.a == 0.0
    assert ParameterSpace.resolve(obj, base, ["all"]).names == ["x.a", "x.b", "x.c", "y.a", "y.b"]
    with pytest.raises(TuningError, match=r"unknown parameter 'x\.z'.*fields are a, b, c"):
        ParameterSpace.resolve(obj, base, ["x.z"])
    with pytest.raises(TuningError, match=r"outside the allowed range \[-5, 5\] of x\.a"):
        ParameterSpace.resolve(obj, base, ["x.a"], {"x.a": (-10.0, 2.0)})
    with pytest.raises(TuningError, match=r"x\.a = 0 \(the base scenario's value\) is outside its bounds \[1, 2\]"):
        ParameterSpace.resolve(obj, base, ["x.a"], {"x.a": (1.0, 2.0)})
    with pytest.raises(TuningError, match="faults.mode' is a str field"):
        ParameterSpace.resolve(obj, base, ["faults.mode"])
    with pytest.raises(TuningError, match="y.b is not tuned|'y.b' is not tuned"):
        ParameterSpace.resolve(obj, base, ["x"], {"y.b": (0.0, 1.0)})
    # elements of float lists; a field without range needs explicit bounds
    reach = ReachObjective()
    rb = load_scenario(reach.schema, None, reach.default_overrides)
    with pytest.raises(TuningError, match=r"'sinusoid.posture_a\[1\]' has no range.*--bound sinusoid.posture_a\[1\]=LO,HI"):
        ParameterSpace.resolve(reach, rb, ["sinusoid.posture_a[1]"])
    sp = ParameterSpace.resolve(reach, rb, ["sinusoid.posture_a[1]", "estimator"], {"sinusoid.posture_a[1]": (-0.3, 0.3)})
    assert sp.names == ["sinusoid.posture_a[1]", "state_estimate_tau_s"]
    assert sp.scenario([1.0, 0.5]).sinusoid.posture_a[1] == 0.3
    assert [p.name for p in ParameterSpace.resolve(reach, rb, ["sinusoid"]).parameters] == \
        ["sinusoid.frequency_hz", "sinusoid.duration_s"]


# ------------------------------------------------------------------ CMA on the analytic objective
def _rows(out):
    return (Path(out) / "history.csv").read_text()


def test_cma_on_quadratic_converges_to_the_known_optimum_and_writes_its_outputs(tmp_path):
    res = tune(tmp_path / "q", QUADRATIC, generations=70, seed=3, workers=0, log=None)
    for k, v in QUADRATIC_OPTIMUM.items():
        assert res.best_params[k] == pytest.approx(v, abs=2e-3), k
    assert res.best_cost < 1e-4  # J(optimum) = 0
    out = tmp_path / "q"
    for f in ("run.json", "checkpoint.pkl", "evaluations.jsonl", "history.csv", "best.yaml", "best.json",
              "convergence.png", "summary.json"):
        assert (out / f).stat().st_size > 0, f
    best = load_scenario(QuadraticScenario, out / "best.yaml")
    assert best == res.best_scenario and best.x.a == res.best_params["x.a"]
    header, *rows = _rows(out).splitlines()
    assert header == "generation,evaluations,best,median,sigma,best_so_far,failures"
    assert len(rows) == 70 and rows[-1].startswith("70,560,")
    assert len(read_evaluations(out)) == 560


def test_same_seed_same_run_serial_or_parallel(tmp_path):
    a = tune(tmp_path / "a", QUADRATIC, generations=4, seed=7, workers=0, log=None, plot=False)
    b = tune(tmp_path / "b", QUADRATIC, generations=4, seed=7, workers=2, log=None, plot=False)
    tune(tmp_path / "c", QUADRATIC, generations=4, seed=8, workers=0, log=None, plot=False)
    assert _rows(tmp_path / "a") == _rows(tmp_path / "b") != _rows(tmp_path / "c")
    assert a.best_params == b.best_params


# ------------------------------------------------------------------ nothing is lost
class _Kill(Exception):
    pass


def _keys(out):
    return [(r["generation"], r["index"]) for r in read_evaluations(out)]


def test_resume_after_an_interruption_repeats_no_evaluation(tmp_path):
    kw = dict(generations=5, seed=11, log=None, plot=False)
    ref = tune(tmp_path / "ref", QUADRATIC, workers=0, **kw)
    seen = []

    def hook(rec):
        seen.append((rec["generation"], rec["index"]))
        if len(seen) == 13:  # mid generation 2 (popsize 8)
            raise _Kill

    with pytest.raises(_Kill):
        tune(tmp_path / "run", QUADRATIC, workers=2, on_evaluation=hook, **kw)
    first = set(_keys(tmp_path / "run"))
    assert len(first) == 13 and max(first)[0] == 2
    with pytest.raises(TuningError, match="--resume"):
        tune(tmp_path / "run", QUADRATIC, workers=0, **kw)
    again = []
    res = tune(tmp_path / "run", QUADRATIC, workers=0, resume=True, on_evaluation=lambda r: again.append(
        (r["generation"], r["index"])), **kw)
    assert not first & set(again)
    keys = _keys(tmp_path / "run")
    assert len(keys) == 40 and max(Counter(keys).values()) == 1
    assert _rows(tmp_path / "run") == _rows(tmp_path / "ref")
    assert (res.best_cost, res.best_params, res.best_key) == (ref.best_cost, ref.best_params, ref.best_key)
    # resuming a finished run with a larger budget continues it; with other settings it refuses
    more = tune(tmp_path / "run", QUADRATIC, workers=0, resume=True, **{**kw, "generations": 6})
    assert more.generations == 6 and len(_keys(tmp_path / "run")) == 48
    with pytest.raises(TuningError, match="seed"):
        tune(tmp_path / "run", QUADRATIC, workers=0, resume=True, **{**kw, "seed": 12})


def test_resume_after_sigkill_of_the_cli_process(tmp_path):
    args = ["--objective", QUADRATIC, "--generations", "5", "--seed", "5", "--set", "delay_s=0.04", "--workers", "1"]
    run, ref = tmp_path / "run", tmp_path / "ref"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.Popen([sys.executable, "-m", "walker.cli", "tune", *args, "--out", str(run)], env=env, cwd=tmp_path,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 60:
            f = run / "evaluations.jsonl"
            if f.exists() and f.read_text().count("\n") >= 19:
                break
            time.sleep(0.02)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
    done = set(_keys(run))
    assert 19 <= len(done) < 40
    again = []
    tune(run, None, workers=0, resume=True, log=None, on_evaluation=lambda r: again.append((r["generation"], r["index"])))
    assert not done & set(again) and len(done) + len(again) == 40
    assert max(Counter(_keys(run)).values()) == 1
    assert cli.main(["tune", *args, "--workers", "0", "--out", str(ref)]) == 0
    assert _rows(run) == _rows(ref)
    assert (run / "best.yaml").read_text() == (ref / "best.yaml").read_text()


# ------------------------------------------------------------------ faults
def _first_generation_x_a(tmp_path, seed):
    tune(tmp_path / "probe", QUADRATIC, generations=1, seed=seed, workers=0, log=None, plot=False)
    return sorted((r["params"]["x.a"], r["index"]) for r in read_evaluations(tmp_path / "probe"))


@pytest.mark.parametrize("mode,error", [("raise", "RuntimeError: scripted fault"), ("nan", "non-finite cost"),
                                        ("hang", "EvaluationTimeout: timed out after 0.5 s")])
def test_a_failing_candidate_gets_the_fall_cost_in_process(tmp_path, mode, error):
    xa = _first_generation_x_a(tmp_path, 2)
    thr = 0.5 * (xa[-1][0] + xa[-2][0])  # only the largest x.a of generation 1 fails
    res = tune(tmp_path / "f", QUADRATIC, overrides=[f"faults.mode={mode}", f"faults.x_a_above={thr}"], generations=3,
               seed=2, workers=0, timeout=0.5, log=None, plot=False)
    recs = {(r["generation"], r["index"]): r for r in read_evaluations(tmp_path / "f")}
    bad = recs[(1, xa[-1][1])]
    assert bad["cost"] == 2 * C0 and error in bad["error"]
    assert len(recs) == res.evaluations == 3 * 8


def test_a_worker_that_dies_or_freezes_gets_the_fall_cost_and_the_run_finishes(tmp_path):
    xa = _first_generation_x_a(tmp_path, 4)
    thr = 0.5 * (xa[-1][0] + xa[-2][0])
    for mode, error in (("exit", "worker process died (exit code 3)"), ("freeze", "EvaluationTimeout: no result")):
        out = tmp_path / mode
        res = tune(out, QUADRATIC, overrides=[f"faults.mode={mode}", f"faults.x_a_above={thr}"], generations=2, seed=4,
                   workers=2, timeout=0.5, grace_s=1.0, log=None, plot=False)
        recs = {(r["generation"], r["index"]): r for r in read_evaluations(out)}
        assert len(recs) == res.evaluations == 16 and max(Counter(_keys(out)).values()) == 1
        bad = recs[(1, xa[-1][1])]
        assert bad["cost"] == 2 * C0 and error in bad["error"], bad["error"]
        assert all(r["error"] is None for k, r in recs.items() if k[0] == 1 and k != (1, xa[-1][1]))


# ------------------------------------------------------------------ Dask
def test_dask_backend_on_a_local_cluster_gives_the_same_run(tmp_path):
    distributed = pytest.importorskip("distributed")
    tune(tmp_path / "local", QUADRATIC, generations=3, seed=9, workers=0, log=None, plot=False)
    xa = _first_generation_x_a(tmp_path, 9)
    thr = 0.5 * (xa[-1][0] + xa[-2][0])
    import dask

    # allowed-failures 0: a task that kills its worker fails at once (the default 3 kills 4 workers per attempt)
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}), \
            distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                     dashboard_address=None, silence_logs=40) as cluster:
        t0 = time.monotonic()
        res = tune(tmp_path / "dask", QUADRATIC, generations=3, seed=9, scheduler=cluster.scheduler_address,
                   timeout=30, log=None, plot=False)
        # a candidate that kills every worker it runs on: Dask gives up on it (KilledWorker), the run goes on
        crash = tune(tmp_path / "crash", QUADRATIC, overrides=["faults.mode=exit", f"faults.x_a_above={thr}"],
                     generations=1, seed=9, scheduler=cluster.scheduler_address, timeout=30, log=None, plot=False)
        assert time.monotonic() - t0 < 60
    assert _rows(tmp_path / "dask") == _rows(tmp_path / "local")
    assert res.evaluations == 24 and len({r["pid"] for r in read_evaluations(tmp_path / "dask")}) == 2
    recs = {r["index"]: r for r in read_evaluations(tmp_path / "crash")}
    assert crash.evaluations == len(recs) == 8
    assert recs[xa[-1][1]]["cost"] == 2 * C0 and "KilledWorker" in recs[xa[-1][1]]["error"]
    assert sum(1 for r in recs.values() if r["error"]) == 1


# ------------------------------------------------------------------ a real (Drake) objective
def test_reach_objective_evaluates_a_short_sinusoid():
    obj = ReachObjective()
    scn = load_scenario(obj.schema, None, obj.default_overrides)
    r = obj.evaluate(scn)
    assert not r.fell and 0.01 < r.cost < 0.3 and len(r.info["joint_nrmse"]) == 4
    assert r.cost == pytest.approx(np.mean(r.info["joint_nrmse"]))


# ------------------------------------------------------------------ command line
@pytest.mark.parametrize("argv,message", [
    (["--params", "x.z"], "unknown parameter 'x.z' for objective 'quadratic': x has no field 'z'; its fields are a, b, c"),
    (["--params", "nope"], "Tunable: x.a, x.b, x.c, y.a, y.b"),
    (["--params", "x.a", "--bound", "x.a=-10,2"], "--bound x.a=-10,2 is outside the allowed range [-5, 5] of x.a"),
    (["--bound", "x.a=3,1"], "need LO < HI"),
    (["--params", "x", "--bound", "x.q=0,1"], "--bound x.q: 'x.q' is not tuned"),
    (["--set", "x.a=9"], "x.a = 9.0 is out of range: allowed [-5.0, 5.0]"),
    (["--cost", "c0=1"], "objective 'quadratic' has no cost options"),
    (["--sigma", "2"], "need 0 < sigma <= 1"),
])
def test_cli_errors_name_the_parameter_and_the_allowed_range(tmp_path, capsys, argv, message):
    assert cli.main(["tune", "--objective", QUADRATIC, "--out", str(tmp_path / "o"), "--workers", "0", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("walker tune: error: ") and message in err, err
    assert not (tmp_path / "o").exists()


def test_cli_resume_without_a_run_and_an_unusable_out_are_clear_errors(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert cli.main(["tune", "--objective", QUADRATIC, "--out", str(empty), "--workers", "0", "--resume"]) == 2
    assert "--resume: " in capsys.readouterr().err and not any(empty.iterdir())
    (tmp_path / "file").write_text("not a folder")
    assert cli.main(["tune", "--objective", QUADRATIC, "--out", str(tmp_path / "file" / "run"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("walker tune: error: --out ") and "is not a folder" in err, err


def test_cli_list_and_dask_error_without_scheduler(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("walker.tuning.backends.DASK_CONNECT_TIMEOUT_S", 0.5)
    assert cli.main(["tune", "--objective", QUADRATIC, "--list"]) == 0
    out = capsys.readouterr().out
    assert "x.a" in out and "[-5, 5]" in out and "groups:" in out
    rc = cli.main(["tune", "--objective", QUADRATIC, "--out", str(tmp_path / "d"), "--scheduler", "tcp://127.0.0.1:1",
                   "--generations", "1"])
    assert rc == 2 and "cannot reach the Dask scheduler at tcp://127.0.0.1:1" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()


def test_screen_walks_the_candidates_below_the_bound(tmp_path, capsys):
    """walker.tuning.screen (results/tuning/robustness_screen.csv): only evaluations with 0 <= cost < bound
    are walked (a fall costs 2c0 - x_fall; the negative cost of the old x_fall bug is no gait)."""
    from walker.tuning import screen

    run = tmp_path / "run-a"
    run.mkdir()
    recs = [{"generation": 1, "index": 0, "cost": 1050.0, "params": {"params.theta0": -0.14}},
            {"generation": 1, "index": 1, "cost": 1995.0, "params": {"params.theta0": -0.10}},
            {"generation": 2, "index": 0, "cost": -2.3e30, "params": {"params.theta0": -0.12}}]
    (run / "evaluations.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    assert screen.candidates([run], 1100.0) == [("run-a", 1, 0, {"params.theta0": -0.14})]
    assert screen.candidates([run], 2000.0, only=["run-a:1:1"]) == [("run-a", 1, 1, {"params.theta0": -0.10})]
    assert screen.main(["--runs", str(run), "--duration", "0.1", "--workers", "1"]) == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert len(lines) == 1 and lines[0]["run"] == "run-a" and lines[0]["fell"] is False and lines[0]["t"] == 0.1


def test_objectives_by_name_or_import_path_and_the_help_lists_only_the_real_ones(tmp_path, capsys):
    from walker.tuning.objectives import get_objective, objective_class, objective_spec

    assert set(OBJECTIVES) == {"walking", "reach"}  # the fault-injecting bowl is a test fixture, not an objective
    assert objective_class(QUADRATIC) is QuadraticObjective and objective_class("walking") is WalkingObjective
    assert objective_spec(QuadraticObjective()) == QUADRATIC and objective_spec(get_objective("reach")) == "reach"
    for spec, message in (("quadratic", "unknown objective 'quadratic': choose one of walking, reach"),
                          ("tests.nowhere:Q", "cannot import module 'tests.nowhere'"),
                          ("tests.tuning_objectives:Nope", "has no 'Nope'"),
                          ("tests.tuning_objectives:QuadraticScenario", "is not a subclass of")):
        assert cli.main(["tune", "--objective", spec, "--out", str(tmp_path / "o"), "--workers", "0"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("walker tune: error: ") and message in err, err
    with pytest.raises(SystemExit):
        cli.main(["tune", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert "walking, reach (default: walking)" in help_text and "quadratic" not in help_text
    # a run of an objective given by import path stores the path, so that --resume finds it again
    tune(tmp_path / "r", QUADRATIC, generations=1, seed=1, workers=0, log=None, plot=False)
    assert json.loads((tmp_path / "r" / "run.json").read_text())["objective"] == QUADRATIC
    assert tune(tmp_path / "r", None, generations=2, workers=0, resume=True, log=None, plot=False).generations == 2
