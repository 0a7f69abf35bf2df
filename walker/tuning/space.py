"""The search space of ``walker tune``: dotted parameter paths into a scenario schema, their bounds
and the normalised CMA-ES coordinates (see :mod:`walker.tuning.run` for the whole run)."""
from __future__ import annotations

import dataclasses
import math
import re
import typing

import numpy as np

from .objectives import Objective


class TuningError(ValueError):
    """Bad tuning settings: an unknown parameter, a bound outside a field's range, a resume mismatch…"""


# ====================================================================== parameter space
_PATH = re.compile(r"^[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*$")


def parse_path(name: str) -> list:
    """``"a.b[2].c"`` → ``["a", "b", 2, "c"]``."""
    if not _PATH.match(name):
        raise TuningError(f"{name!r} is not a parameter name (dotted field names, e.g. sinusoid.frequency_hz or gains[3])")
    return [int(t[1:-1]) if t.startswith("[") else t for t in re.findall(r"[A-Za-z_]\w*|\[\d+\]", name)]


def format_path(parts) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (("." if out else "") + p)
    return out


def _is_list(tp) -> bool:
    return typing.get_origin(tp) in (list, typing.List)


def _node(schema, instance, parts):
    """(type, metadata, value) of the field at ``parts``; LookupError naming what exists."""
    tp, md, val = schema, {}, instance
    for i, p in enumerate(parts):
        here = format_path(parts[:i]) or schema.__name__
        if isinstance(p, str):
            if not dataclasses.is_dataclass(tp):
                raise LookupError(f"{here} has no fields")
            fields = {f.name: f for f in dataclasses.fields(tp)}
            if p not in fields:
                raise LookupError(f"{here} has no field {p!r}; its fields are {', '.join(fields)}")
            tp, md, val = typing.get_type_hints(tp)[p], dict(fields[p].metadata), getattr(val, p)
        else:
            if not _is_list(tp):
                raise LookupError(f"{here} is not a list")
            (tp,) = typing.get_args(tp) or (object,)
            if p >= len(val):
                raise LookupError(f"{here} has {len(val)} elements, no [{p}]")
            val = val[p]
    return tp, md, val


def _leaves(tp, md, val, parts):
    """Every float leaf (field or element of a float list) under a node: (parts, metadata, value)."""
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        for f in dataclasses.fields(tp):
            yield from _leaves(hints[f.name], dict(f.metadata), getattr(val, f.name), parts + [f.name])
    elif _is_list(tp) and typing.get_args(tp) == (float,):
        for i, v in enumerate(val):
            yield parts + [i], md, v
    elif tp is float:
        yield parts, md, val


def _set(obj, parts, value):
    """A copy of ``obj`` with the leaf at ``parts`` replaced (works for frozen dataclasses)."""
    head, rest = parts[0], parts[1:]
    if isinstance(head, int):
        out = list(obj)
        out[head] = _set(out[head], rest, value) if rest else value
        return out
    new = _set(getattr(obj, head), rest, value) if rest else value
    return dataclasses.replace(obj, **{head: new})


@dataclasses.dataclass(frozen=True)
class Parameter:
    """One tuned scalar: dotted ``name``, bounds [lo, hi], value ``x0`` in the base scenario."""

    name: str
    lo: float
    hi: float
    x0: float

    def encode(self, x: float) -> float:
        return (x - self.lo) / (self.hi - self.lo)

    def decode(self, z: float) -> float:
        return float(self.lo + min(max(float(z), 0.0), 1.0) * (self.hi - self.lo))


class ParameterSpace:
    """The tuned parameters of a base scenario and the map ``z ∈ [0,1]^n`` ↔ scenario."""

    def __init__(self, base, parameters):
        self.base = base
        self.parameters = list(parameters)
        self._parts = [parse_path(p.name) for p in self.parameters]

    @property
    def names(self) -> list:
        return [p.name for p in self.parameters]

    @property
    def z0(self) -> np.ndarray:
        return np.array([p.encode(p.x0) for p in self.parameters])

    def values(self, z) -> dict:
        return {p.name: p.decode(zi) for p, zi in zip(self.parameters, z)}

    def scenario(self, z):
        scn = self.base
        for parts, p, zi in zip(self._parts, self.parameters, z):
            scn = _set(scn, parts, p.decode(zi))
        return scn

    @classmethod
    def resolve(cls, objective: Objective, base, names=None, bounds=None) -> "ParameterSpace":
        """Resolve ``names`` (fields, prefixes, groups) against ``objective.schema``.

        ``bounds``: ``{name: (lo, hi)}`` keyed by a leaf name or by a name given in ``names``.
        Raises :class:`TuningError` naming the parameter and the allowed range.
        """
        schema = objective.schema
        groups = dict(objective.groups)
        names = list(names) if names else list(objective.default_params)
        if not names:
            raise TuningError(f"objective {objective.name!r} has no default parameters: give --params")
        user = {k: _pair(k, v) for k, v in (bounds or {}).items()}
        defaults = dict(objective.default_bounds)
        chosen: dict[str, tuple] = {}  # leaf name -> (metadata, value, requested name)
        for name in names:
            targets, is_group = (groups[name], True) if name in groups else ((name,), False)
            found = 0
            for target in targets:
                parts = parse_path(target)
                try:
                    tp, md, val = _node(schema, base, parts)
                except LookupError as e:
                    what = f"group {name!r} of objective {objective.name!r} names {target!r}, but" if is_group else \
                        f"unknown parameter {name!r} for objective {objective.name!r}:"
                    raise TuningError(f"{what} {e}. Tunable: {_tunable_summary(objective, base)}") from None
                explicit_leaf = not is_group and not dataclasses.is_dataclass(tp) and not _is_list(tp)
                if explicit_leaf and tp is not float:
                    raise TuningError(f"parameter {name!r} is a {getattr(tp, '__name__', tp)} field: only float fields "
                                      f"(or elements of float lists) can be tuned")
                for lparts, lmd, lval in _leaves(tp, md, val, parts):
                    leaf = format_path(lparts)
                    has = "range" in lmd or leaf in user or name in user or leaf in defaults
                    if not has:
                        if explicit_leaf or (not is_group and _is_list(tp)):
                            raise TuningError(f"parameter {leaf!r} has no range in {schema.__name__}: give its bounds "
                                              f"with --bound {leaf}=LO,HI")
                        continue
                    chosen.setdefault(leaf, (lmd, lval, name))
                    found += 1
            if not found:
                raise TuningError(f"{name!r} selects no bounded float field of {schema.__name__}")
        for key in user:
            if key not in chosen and key not in names:
                raise TuningError(f"--bound {key}: {key!r} is not tuned (tuned: {', '.join(chosen)})")
        params = []
        for leaf, (md, x0, requested) in chosen.items():
            rng = md.get("range")
            if leaf in user or requested in user:
                lo, hi = user.get(leaf, user.get(requested))
                if rng is not None and (lo < rng[0] or hi > rng[1]):
                    raise TuningError(f"--bound {leaf}={lo:g},{hi:g} is outside the allowed range [{rng[0]:g}, {rng[1]:g}] of {leaf}")
            elif leaf in defaults:
                lo, hi = _pair(leaf, defaults[leaf])
            else:
                lo, hi = float(rng[0]), float(rng[1])
            if not lo < hi:
                raise TuningError(f"parameter {leaf!r}: empty bounds [{lo:g}, {hi:g}] (need lo < hi)")
            x0 = float(x0)
            if not lo <= x0 <= hi:
                raise TuningError(f"{leaf} = {x0:g} (the base scenario's value) is outside its bounds [{lo:g}, {hi:g}]: "
                                  f"change the scenario (--set {leaf}=...) or the bounds (--bound {leaf}=LO,HI)")
            params.append(Parameter(leaf, float(lo), float(hi), x0))
        return cls(base, params)


def _pair(name, v) -> tuple:
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        raise TuningError(f"bounds of {name!r} must be two numbers LO,HI, got {v!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise TuningError(f"bounds of {name!r} must be finite, got [{lo}, {hi}]")
    if not lo < hi:
        raise TuningError(f"bounds of {name!r}: need LO < HI, got [{lo:g}, {hi:g}]")
    return lo, hi


def tunable(objective: Objective, base) -> list:
    """Every bounded float leaf of the schema: (name, (lo, hi), value, doc)."""
    out = []
    for parts, md, val in _leaves(objective.schema, {}, base, []):
        if "range" in md:
            out.append((format_path(parts), md["range"], val, md.get("doc", "")))
    return out


def _tunable_summary(objective, base, limit=24) -> str:
    names = [t[0] for t in tunable(objective, base)]
    s = ", ".join(names[:limit]) + (f", … ({len(names)} in all)" if len(names) > limit else "")
    if objective.groups:
        s += "; groups: " + ", ".join(objective.groups)
    return s + "; `walker tune --list` shows them with their ranges"


# ====================================================================== evaluation
