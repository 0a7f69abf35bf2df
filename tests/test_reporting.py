"""The monitored run: a stop condition ends the run at its step, Drake's divergence errors end it
cleanly, and every other error propagates (it is a bug, not a divergence)."""
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import LeafSystem

from walker.studies.reporting import advance_monitored, is_divergence


class _Counter(LeafSystem):
    """x_{k+1} = x_k + 1 every 1 ms; raises ``error`` at the update after ``raise_at`` steps."""

    def __init__(self, error=None, raise_at=10**9):
        super().__init__()
        self.error, self.raise_at = error, raise_at
        self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self._update)

    def _update(self, context, xd):
        x = context.get_discrete_state_vector().GetAtIndex(0)
        if x >= self.raise_at:
            raise self.error
        xd.get_mutable_vector().SetAtIndex(0, x + 1.0)


def _run(system, check=None, t_end=0.1):
    sim = Simulator(system)
    sim.Initialize()
    return sim, advance_monitored(sim, t_end, check, chunk=0.05)


def test_a_check_stops_the_run_at_the_step_it_fires():
    def check(ctx):
        return "x reached 17" if ctx.get_discrete_state_vector().GetAtIndex(0) >= 17 else None

    sim, reason = _run(_Counter(), check)
    assert reason == "x reached 17"
    assert sim.get_context().get_time() == pytest.approx(0.017)  # x = 1000 t; not the 0.05-s chunk boundary
    assert sim.get_context().get_discrete_state_vector().GetAtIndex(0) == 17


def test_drake_divergence_ends_the_run_and_other_errors_propagate():
    assert is_divergence(RuntimeError("Detected NaN in applied generalized force input port."))
    assert not is_divergence(RuntimeError("index out of range"))
    assert not is_divergence(ValueError("Detected NaN"))
    _, reason = _run(_Counter(RuntimeError("Detected NaN in applied generalized force input port."), raise_at=5))
    assert reason.startswith("simulation stopped at t = ") and "non-finite signal" in reason
    for error in (RuntimeError("some bug"), ValueError("some bug"), ZeroDivisionError("float division by zero")):
        with pytest.raises(type(error), match="bug|division"):
            _run(_Counter(error, raise_at=5))
    sim, reason = _run(_Counter())
    assert reason is None and sim.get_context().get_time() == pytest.approx(0.1)
    np.testing.assert_equal(sim.get_context().get_discrete_state_vector().GetAtIndex(0), 100)
