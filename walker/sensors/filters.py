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


#: discretisations of the first-order filters: ``zoh`` (input held over each period, the as-built form,
#: output = state) and ``foh`` (input linear between samples, output with feedthrough; see :func:`foh_coefficient`)
HOLDS = ("zoh", "foh")


def foh_coefficient(tau: float, period: float) -> float:
    """Feedthrough ``c = 1 − (τ/h)(1 − a)`` of the first-order-hold discretisation of ``1/(τ s + 1)``.

    For an input moving linearly from ``u_{k-1}`` to ``u_k`` over the period the exact solution is

    .. math:: y_k = a\\,y_{k-1} + (1 - a)\\,u_{k-1} + c\\,(u_k - u_{k-1}),

    i.e. with the state ``z_k = y_k − c u_k``: ``z_{k+1} = a z_k + (1 − a)(1 − c) u_k``,
    ``y_k = z_k + c u_k``. The zero-order hold (``y_k = x_k``) reads a sampled signal as if it had
    been held since the last sample, which lags a continuous one by h/2 (an LPF_τ of a ramp lags
    it by h/(1 − a) ≈ τ + h/2 instead of τ: 3.03 ms for τ = 2.5 ms at h = 1 ms); the first-order hold
    follows the continuous filter exactly for a piecewise-linear input (ramp lag τ). ``tau = 0``
    gives c = 1 (y = u, undelayed).
    """
    a = lowpass_coefficient(tau, period)
    return 1.0 if tau == 0 else 1.0 - (tau / period) * (1.0 - a)


def lowpass_step(x: np.ndarray, u: np.ndarray, a: float) -> np.ndarray:
    """One exact step ``x_{k+1} = a x_k + (1-a) u_k``."""
    return a * x + (1.0 - a) * u


def low_pass_filter(tau: float, size: int, period: float, initial_state=None, hold: str = "zoh") -> LinearSystem:
    """A bank of ``size`` identical discrete low-pass filters ``LPF_tau`` (C++).

    ``hold="zoh"`` (as built): input ``u`` (size), output ``y = x`` (size, no direct feedthrough).
    ``hold="foh"``: the first-order-hold form of :func:`foh_coefficient`, state ``z``, output
    ``y = z + c u`` (direct feedthrough); :func:`lowpass_state_for_output` gives the state of an output.
    ``initial_state`` (scalar or vector) becomes the default state of new contexts.
    """
    if hold not in HOLDS:
        raise ValueError(f"hold must be one of {', '.join(HOLDS)}, got {hold!r}")
    a = lowpass_coefficient(tau, period)
    eye = np.eye(size)
    if hold == "zoh":
        sys = LinearSystem(A=a * eye, B=(1.0 - a) * eye, C=eye, D=np.zeros((size, size)), time_period=period)
    else:
        c = foh_coefficient(tau, period)
        sys = LinearSystem(A=a * eye, B=(1.0 - a) * (1.0 - c) * eye, C=eye, D=c * eye, time_period=period)
    sys.set_name(f"lpf_{tau:g}s")
    if initial_state is not None:
        sys.configure_default_state(np.broadcast_to(np.asarray(initial_state, float), (size,)).copy())
    return sys


def lowpass_state_for_output(y, u, tau: float, period: float, hold: str = "zoh") -> np.ndarray:
    """The state of a :func:`low_pass_filter` whose output is ``y`` while its input is ``u``
    (``y`` itself for ``zoh``, ``y − c u`` for ``foh``); ``y = u`` is the settled filter."""
    y = np.asarray(y, float)
    if hold == "zoh":
        return y.copy()
    if hold != "foh":
        raise ValueError(f"hold must be one of {', '.join(HOLDS)}, got {hold!r}")
    return y - foh_coefficient(tau, period) * np.asarray(u, float)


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
