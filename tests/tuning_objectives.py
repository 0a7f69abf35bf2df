"""Test-only tuning objectives: loaded by import path, ``tune(out, QUADRATIC)`` or
``walker tune --objective tests.tuning_objectives:QuadraticObjective`` (not a user-facing objective:
it is a bowl with scripted faults for the tuner's own tests and benchmarks).

``QuadraticObjective`` -- J = Σ w_k (v_k − v*_k)², an analytic bowl with a known optimum
(:data:`QUADRATIC_OPTIMUM`, J = 0) and scripted faults (raise, NaN, hang, freeze, worker exit),
no Drake, so its worker processes start fast.
"""
import os
import signal
import time
from dataclasses import dataclass

from walker.model.scenario import field
from walker.tuning.objectives import EvalResult, Objective

#: the import path of :class:`QuadraticObjective` (what ``--objective`` takes)
QUADRATIC = "tests.tuning_objectives:QuadraticObjective"

#: the optimum of :class:`QuadraticObjective` and the curvature of each coordinate
QUADRATIC_OPTIMUM = {"x.a": 1.0, "x.b": -2.0, "x.c": 0.5, "y.a": 3.0, "y.b": -0.75}
QUADRATIC_WEIGHTS = {"x.a": 1.0, "x.b": 4.0, "x.c": 16.0, "y.a": 2.0, "y.b": 8.0}


@dataclass
class QuadraticX:
    a: float = field(0.0, range=(-5.0, 5.0))
    b: float = field(0.0, range=(-5.0, 5.0))
    c: float = field(0.0, range=(-5.0, 5.0))


@dataclass
class QuadraticY:
    a: float = field(0.0, range=(-5.0, 5.0))
    b: float = field(0.0, range=(-5.0, 5.0))


@dataclass
class QuadraticFaults:
    """Scripted failures for tests: ``mode`` happens when ``x.a`` > ``x_a_above``."""

    mode: str = field("none", choices=("none", "raise", "nan", "hang", "freeze", "exit"),
                      doc="raise: RuntimeError; nan: NaN cost; hang: sleep (a soft time limit interrupts it); "
                          "freeze: sleep with SIGALRM blocked (only killing the worker ends it); exit: os._exit(3)")
    x_a_above: float = field(5.0, range=(-5.0, 5.0))


@dataclass
class QuadraticScenario:
    """Scenario of the analytic test objective (every tunable field bounded to [-5, 5])."""

    x: QuadraticX = field(QuadraticX())
    y: QuadraticY = field(QuadraticY())
    delay_s: float = field(0.0, range=(0.0, 600.0), doc="sleep this long per evaluation (throughput tests)")
    faults: QuadraticFaults = field(QuadraticFaults())


class QuadraticObjective(Objective):
    """J = Σ w_k (v_k − v*_k)², optimum :data:`QUADRATIC_OPTIMUM` (J = 0), no Drake."""

    name = "quadratic"
    description = "analytic bowl with a known optimum (tests)"
    groups = {"all": ("x", "y")}
    default_params = ("x", "y")

    @property
    def schema(self):
        return QuadraticScenario

    def evaluate(self, scenario) -> EvalResult:
        v = {"x.a": scenario.x.a, "x.b": scenario.x.b, "x.c": scenario.x.c, "y.a": scenario.y.a, "y.b": scenario.y.b}
        if scenario.delay_s:
            time.sleep(scenario.delay_s)
        f = scenario.faults
        if f.mode != "none" and scenario.x.a > f.x_a_above:
            if f.mode == "raise":
                raise RuntimeError(f"scripted fault: x.a = {scenario.x.a} > {f.x_a_above}")
            if f.mode == "nan":
                return EvalResult(float("nan"))
            if f.mode == "exit":
                os._exit(3)
            if f.mode == "freeze":
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(1e6)
        cost = sum(QUADRATIC_WEIGHTS[k] * (v[k] - QUADRATIC_OPTIMUM[k]) ** 2 for k in v)
        return EvalResult(float(cost), info={"pid": os.getpid()})
