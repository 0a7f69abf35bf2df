"""Small output helpers shared by the commands: JSON conversion and progress lines."""
from __future__ import annotations

import math
import sys

import numpy as np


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


#: errors that mean "the simulation diverged": Drake's NaN checks, a compiled kernel dividing by zero
SIMULATION_ERRORS = (RuntimeError, ArithmeticError, ValueError)


def advance_in_chunks(simulator, t_end: float, chunk: float, check=None, progress=None):
    """Advance ``simulator`` to ``t_end`` in steps of ``chunk`` seconds; returns ``None`` or why it stopped.

    After each chunk ``check(t)`` may return a reason (a string) to stop; a simulation error
    (:data:`SIMULATION_ERRORS`) stops with its message. ``progress(t, t_end)`` is called after
    every chunk that did not stop the run.
    """
    ctx = simulator.get_context()
    t = ctx.get_time()
    while t < t_end - 1e-9:
        t = min(t + chunk, t_end)
        try:
            simulator.AdvanceTo(t)
        except SIMULATION_ERRORS as e:
            return f"simulation stopped at t = {ctx.get_time():.3f} s: non-finite signal ({e})"
        reason = check(t) if check is not None else None
        if reason:
            return reason
        if progress is not None:
            progress(t, t_end)
    return None
