"""Helpers shared by the studies: a monitored run, JSON conversion and progress lines."""
from __future__ import annotations

import math
import re
import sys

import numpy as np
from pydrake.systems.framework import EventStatus


def jsonable(x):
    """``x`` with numpy types turned into plain Python; non-finite floats become ``None`` (JSON null),
    anything else unknown its ``repr``."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    if x is None or isinstance(x, str):
        return x
    return repr(x)


def progress_printer(label: str, step_fraction: float = 0.05, stream=None):
    """A ``report(t, t_end)`` callback that rewrites one progress line every ``step_fraction`` of the run."""
    out = sys.stderr if stream is None else stream
    state = {"last": -1.0}

    def report(t, t_end):
        frac = t / t_end if t_end > 0 else 1.0
        done = t >= t_end - 1e-9
        if frac - state["last"] >= step_fraction or done:
            state["last"] = frac
            out.write(f"\r{label}: {100 * frac:5.1f} %  (t = {t:7.2f} / {t_end:.2f} s)")
            if done:
                out.write("\n")
            out.flush()

    return report


#: Drake's own messages for a run that diverged: a non-finite value caught by a Drake check
#: ("Detected NaN in applied generalized force input port") or a contact solver that failed on
#: such values. Any other exception is a bug and propagates.
DRAKE_DIVERGENCE = re.compile(r"\bNaN\b|non-finite|not finite|failed to converge|solver failed", re.IGNORECASE)


def is_divergence(error: BaseException) -> bool:
    """Whether ``error`` is Drake's report of a diverged simulation (:data:`DRAKE_DIVERGENCE`)."""
    return isinstance(error, RuntimeError) and DRAKE_DIVERGENCE.search(str(error)) is not None


def advance_monitored(simulator, t_end: float, check=None, progress=None, chunk: float = 0.05):
    """Advance ``simulator`` to ``t_end``; returns ``None`` or why it stopped early.

    ``check(root_context)`` runs as the simulator's monitor (``Simulator.set_monitor``) after every
    step; a reason (a string) it returns ends the run at that step. A Drake divergence error
    (:func:`is_divergence`) ends it with its message; any other exception propagates.
    The simulator is advanced to every multiple of ``chunk`` seconds in turn, and
    ``progress(t, t_end)`` is called at each of them.
    """
    stop = {}
    if check is not None:
        def monitor(root_context):
            reason = check(root_context)
            if reason:
                stop["reason"] = reason
                # the system argument: Drake 1.58 accepts only a System here (1.51 also took None)
                return EventStatus.ReachedTermination(simulator.get_system(), reason)
            return EventStatus.Succeeded()

        simulator.set_monitor(monitor)
    ctx = simulator.get_context()
    t = ctx.get_time()
    try:
        while t < t_end - 1e-9:
            t = min(t + chunk, t_end)
            try:
                simulator.AdvanceTo(t)
            except RuntimeError as e:
                if not is_divergence(e):
                    raise
                return f"simulation stopped at t = {ctx.get_time():.3f} s: non-finite signal ({e})"
            if "reason" in stop:
                return stop["reason"]
            if progress is not None:
                progress(t, t_end)
    finally:
        if check is not None:
            simulator.clear_monitor()
    return None
