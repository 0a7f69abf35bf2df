"""Every system keeps its per-simulation state in its Context (state or cache), not in attributes:
two simulators of ONE walking diagram, advanced alternately, give exactly what each gives alone —
for the block diagram (:func:`walker.diagrams.build_walker`, every block of every layer) and for the
fused controller (:func:`walker.fused.build_fused_walker`).

Both simulators run in this process on this machine, so their results must agree bit for bit;
any state a block kept in a Python attribute (a private plant context, a memo, a filter) would be
shared by the two and make the interleaved runs differ from the separate ones.
"""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from walker.diagrams import build_walker
from walker.fused import build_fused_walker

T_END = 0.15  # s: every block updates 150 times
STEP = 1e-3  # s: one period: each simulator takes one step before the other one's turn


def _start(wd, speed):
    sim = Simulator(wd.diagram)
    wd.initialize(sim.get_mutable_context(), forward_speed=speed)
    sim.Initialize()
    return sim


def _result(wd, sim):
    ctx = sim.get_context()
    logs = {name: lg.FindLog(ctx).data().copy() for name, lg in wd.loggers.items()}
    return wd.plant.GetPositionsAndVelocities(wd.plant.GetMyContextFromRoot(ctx)), logs


@pytest.mark.parametrize("build", [build_walker, build_fused_walker], ids=["block_diagram", "fused"])
def test_two_simulators_of_one_diagram_interleaved_equal_separate_runs(build):
    wd = build(period=1e-3)
    speeds = (1.3, 0.9)  # different starts, so that shared state would show
    alone = []
    for v in speeds:
        sim = _start(wd, v)
        sim.AdvanceTo(T_END)
        alone.append(_result(wd, sim))
    sims = [_start(wd, v) for v in speeds]
    t = 0.0
    while t < T_END - 1e-12:
        t = min(t + STEP, T_END)
        for sim in sims:
            sim.AdvanceTo(t)
    both = [_result(wd, sim) for sim in sims]
    # the two starts really differ (else the comparison below would be vacuous)
    assert np.max(np.abs(alone[0][0] - alone[1][0])) > 1e-3
    for (x_alone, logs_alone), (x_both, logs_both) in zip(alone, both):
        assert np.array_equal(x_alone, x_both)
        for name in logs_alone:
            assert np.array_equal(logs_alone[name], logs_both[name]), name
