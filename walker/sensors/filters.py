"""Exact discretisations of the model's first-order filters, and transport delays.

The Simulink model (MODEL_SPEC §1.3, §2.10, §5, §8 item 1) uses continuous
first-order blocks

* ``LPF_tau``  = 1/(tau s + 1)      (low-pass),
* ``DER_tau``  = s/(tau s + 1)      (filtered derivative),

and, in the stance reflexes only, pure transport delays (the walking diagram holds those
as a ring buffer inside :class:`walker.spinal.stance_reflexes.DelayedStanceReflexes`; :func:`transport_delay`
is the general C++ block for other diagrams). Here every block is
discrete with period ``h``. For an input held constant over each period (zero-order
hold) the low-pass filter has the exact discrete form

.. math::

    x_{k+1} = a\\,x_k + (1 - a)\\,u_k,\\qquad a = e^{-h/\\tau},\\qquad y_k = x_k

and since ``DER_tau = (1 - LPF_tau)/tau`` the filtered derivative is

.. math::

    y_k = (u_k - x_k)/\\tau

with ``x`` the state of a low-pass filter of ``u`` (this output has direct
feedthrough from ``u``). Zero initial state of a ``DER`` block reproduces the
start-up spike ``u(0)/tau`` of the reference model (MODEL_SPEC §2.9).

The factories below return Drake's C++ ``LinearSystem`` and ``DiscreteTimeDelay``
(≈1 µs per step, versus ≈8 µs for a Python block); the pure functions
:func:`lowpass_coefficient` and :func:`lowpass_step` serve the Python blocks that
filter internally (e.g. ``StretchReflex``).
"""
from __future__ import annotations

import math

import numpy as np
from pydrake.systems.primitives import DiscreteTimeDelay, LinearSystem


def lowpass_coefficient(tau: float, period: float) -> float:
    """``a = exp(-period/tau)`` of the exact ZOH discretisation of ``1/(tau s + 1)``.

    ``tau = 0`` means a transparent filter (a = 0: the state follows the input
    with one period of lag).
    """
    if period <= 0:
        raise ValueError(f"period must be > 0 s, got {period}")
    if tau < 0:
        raise ValueError(f"tau must be >= 0 s, got {tau}")
    return 0.0 if tau == 0 else math.exp(-period / tau)


def lowpass_step(x: np.ndarray, u: np.ndarray, a: float) -> np.ndarray:
    """One exact step ``x_{k+1} = a x_k + (1-a) u_k``."""
    return a * x + (1.0 - a) * u


def low_pass_filter(tau: float, size: int, period: float, initial_state=None) -> LinearSystem:
    """A bank of ``size`` identical discrete low-pass filters ``LPF_tau`` (C++).

    Input ``u`` (size), output ``y = x`` (size, no direct feedthrough).
    ``initial_state`` (scalar or vector) becomes the default state of new contexts.
    """
    a = lowpass_coefficient(tau, period)
    eye = np.eye(size)
    sys = LinearSystem(A=a * eye, B=(1.0 - a) * eye, C=eye, D=np.zeros((size, size)), time_period=period)
    sys.set_name(f"lpf_{tau:g}s")
    if initial_state is not None:
        sys.configure_default_state(np.broadcast_to(np.asarray(initial_state, float), (size,)).copy())
    return sys


def filtered_derivative(tau: float, size: int, period: float) -> LinearSystem:
    """A bank of discrete filtered derivatives ``DER_tau = s/(tau s + 1)`` (C++).

    Zero initial state (as in the reference model): the first output is ``u(0)/tau``.
    Output has direct feedthrough from the input.
    """
    if tau <= 0:
        raise ValueError(f"filtered-derivative tau must be > 0 s, got {tau}")
    a = lowpass_coefficient(tau, period)
    eye = np.eye(size)
    sys = LinearSystem(A=a * eye, B=(1.0 - a) * eye, C=-eye / tau, D=eye / tau, time_period=period)
    sys.set_name(f"der_{tau:g}s")
    return sys


def transport_delay(delay: float, size: int, period: float) -> DiscreteTimeDelay:
    """A pure transport delay ``y(t) = u(t - delay)`` (output 0 before ``delay``), C++.

    ``delay`` must be a whole multiple of ``period`` (ARCHITECTURE: "The transport
    delays must be whole multiples of the neural period"); otherwise a clear error.
    """
    steps = delay / period
    n = int(round(steps))
    if n < 1 or abs(steps - n) > 1e-9:
        raise ValueError(
            f"transport delay {delay} s is not a whole multiple (>= 1) of the period {period} s; "
            f"choose a period that divides it"
        )
    sys = DiscreteTimeDelay(update_sec=period, delay_time_steps=n, vector_size=size)
    sys.set_name(f"delay_{delay:g}s")
    return sys
