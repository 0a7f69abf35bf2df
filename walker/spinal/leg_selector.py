"""Leg selection, the Spinal Layer's switches (MODEL_SPEC §5): :class:`LegSelector`."""
from __future__ import annotations

from pydrake.systems.framework import LeafSystem

from ..model.params import N_MUSCLES, N_MUSCLES_LEG


class LegSelector(LeafSystem):
    """The Spinal Layer's switches (MODEL_SPEC §5 "Leg selection").

    .. math::

        S_L = \\begin{cases} S_{st,L} & \\text{LeftRight} \\\\ S_{sw,L} & \\text{else}\\end{cases},\\qquad
        S_R = \\begin{cases} S_{sw,R} & \\text{LeftRight} \\\\ S_{st,R} & \\text{else}\\end{cases}

    Inputs ``stance_stimulation_left`` (11), ``stance_stimulation_right`` (11),
    ``swing_stimulation`` (22, left then right), ``left_stance`` (1: the FSM's LeftRight
    flag, 1 ⇔ left leg in stance; > 0.5 counts as true), ``trailing_stance`` (1, optional,
    :class:`walker.supraspinal.state_machine.GaitStateMachine`): while 1 the swing leg too keeps its stance
    stimulation (a double-support window; unconnected = 0, as built). Output
    ``stimulation`` (22). Stateless, direct feedthrough from every input.
    """

    def __init__(self):
        super().__init__()
        n = N_MUSCLES_LEG
        self.stance_stimulation_left_port = self.DeclareVectorInputPort("stance_stimulation_left", n)
        self.stance_stimulation_right_port = self.DeclareVectorInputPort("stance_stimulation_right", n)
        self.swing_stimulation_port = self.DeclareVectorInputPort("swing_stimulation", N_MUSCLES)
        self.left_stance_port = self.DeclareVectorInputPort("left_stance", 1)
        self.trailing_stance_port = self.DeclareVectorInputPort("trailing_stance", 1)
        self.stimulation_port = self.DeclareVectorOutputPort("stimulation", N_MUSCLES, self._CalcStimulation)

    def _CalcStimulation(self, context, output):
        n = N_MUSCLES_LEG
        s = self.swing_stimulation_port.Eval(context)  # a fresh array: safe to overwrite
        left = self.left_stance_port.Eval(context)[0] > 0.5
        both = self.trailing_stance_port.HasValue(context) and self.trailing_stance_port.Eval(context)[0] > 0.5
        if left or both:
            s[:n] = self.stance_stimulation_left_port.Eval(context)
        if not left or both:
            s[n:] = self.stance_stimulation_right_port.Eval(context)
        output.SetFromVector(s)
