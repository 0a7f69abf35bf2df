"""Movement goals as a function of time for the planner (the reaching studies' supraspinal input):
:class:`MovementSchedule`, built from Drake's C++ sources."""
from __future__ import annotations

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, Demultiplexer, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from ..model.params import N_JOINTS


class MovementSchedule(Diagram):
    """Piecewise-constant movement goals for the planner, as a function of time (C++ sources).

    Movement ``k`` starts at ``starts[k]``, lasts ``durations[k]`` and aims at
    ``targets[k]`` (8 joint angles, zero target velocity and acceleration).
    Outputs ``target`` (24), ``phase`` (2: k, duration) and ``swing_mask`` (8).
    After the last movement its (expired) phase persists: the planner then commands
    zero acceleration and the reflexes hold the leg. Built from Drake's
    ``TrajectorySource`` (zero-order hold) so that it costs no Python per step.
    """

    def __init__(self, starts, durations, targets, mask):
        super().__init__()
        self.starts = np.asarray(starts, float)
        self.durations = np.asarray(durations, float)
        self.targets = np.asarray(targets, float).reshape(-1, N_JOINTS)
        self.mask = np.asarray(mask, float)
        n = len(self.starts)
        values = np.zeros((3 * N_JOINTS + 2, n))
        values[:N_JOINTS] = self.targets.T
        values[3 * N_JOINTS] = np.arange(n)
        values[3 * N_JOINTS + 1] = self.durations
        # ZOH breaks: the movement k holds on [starts[k], starts[k+1]); one extra break ends the last one
        breaks = np.append(self.starts, self.starts[-1] + max(self.durations[-1], 1e-3))
        values = np.hstack([values, values[:, -1:]])
        b = DiagramBuilder()
        src = b.AddNamedSystem("goals", TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, values)))
        demux = b.AddNamedSystem("split", Demultiplexer([3 * N_JOINTS, 2]))
        b.Connect(src.get_output_port(), demux.get_input_port())
        mask_src = b.AddNamedSystem("mask", ConstantVectorSource(self.mask))
        b.ExportOutput(demux.get_output_port(0), "target")
        b.ExportOutput(demux.get_output_port(1), "phase")
        b.ExportOutput(mask_src.get_output_port(), "swing_mask")
        b.BuildInto(self)

    @property
    def end_time(self) -> float:
        return float(self.starts[-1] + self.durations[-1])
