"""walker: a Drake-based neuromuscular model of human walking (Ramadan et al., Sci. Rep. 2022).

The Python API (the README's example)::

    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    import walker

    scn = walker.walk_scenario("drake", duration_s=1.0)       # a parameter set + scenario fields
    builder = DiagramBuilder()
    w = walker.build_walker(builder=builder, log=["muscles.force"], **walker.build_options(scn))
    sim = Simulator(builder.Build())
    w.initialize(sim.get_mutable_context(), **walker.initial_options(scn))
    sim.AdvanceTo(scn.duration_s)
    force = w.loggers["muscles.force"].FindLog(sim.get_context())   # sample_times(), data() (22 × T)

Builders (:mod:`walker.diagrams`, :mod:`walker.fused`): :func:`build_walker`, :func:`build_fixed_trunk`,
:func:`build_fused_walker` and their typed handles :class:`WalkerDiagram`, :class:`FixedTrunkDiagram`,
:class:`FusedWalkerDiagram`, :class:`ControllerCore`. Scenarios and results of the studies
(:mod:`walker.studies`): :class:`WalkScenario` / :func:`simulate_walk` / :class:`WalkResult`,
:class:`ReachScenario` / :func:`simulate_reach`, :class:`PushScenario` / :func:`run_push`,
:class:`RobustnessScenario`, :func:`tune` / :class:`TuneResult`. Parameters (:mod:`walker.model.params`):
:class:`ControllerParams`, :data:`PARAM_SETS`, :func:`load_params_file`. Single blocks driven alone:
:mod:`walker.studies.blockwise`.

The names are loaded on first use (``import walker`` does not import Drake).
"""
from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import sys
from pathlib import Path

__version__ = "0.1.0"

#: folders and files of the package that hold no compiled kernel and that no kernel imports from
#: (the layers below ``studies`` never import upward: tests/test_layout.py)
_NO_KERNELS = ("studies", "tuning", "cli.py", "__init__.py")


def kernel_sources_digest(root: Path | None = None) -> str:
    """SHA-1 (16 hex digits) of every package source a compiled kernel can depend on."""
    root = Path(__file__).resolve().parent if root is None else root
    h = hashlib.sha1()
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root)
        if rel.parts[0] in _NO_KERNELS or "__pycache__" in rel.parts:
            continue
        h.update(str(rel).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _kernel_cache() -> None:
    """Key numba's on-disk cache by the kernel sources, not by each function's own file.

    numba's default cache (``cache=True``, ``__pycache__`` beside each source) is invalidated only
    when the *function's own file* changes: a kernel that inlines a constant or a ``@njit`` helper
    from another module keeps its stale machine code after that module is edited (this happened:
    a heading-control sign and an obstacle table were silently old). Here the cache lives in
    ``walker/__pycache__/numba/<digest of the kernel sources>`` (or ``~/.cache/walker/numba/…`` if the
    package folder is not writable), so any edit of a kernel source starts a fresh cache; older
    digests are removed. A ``NUMBA_CACHE_DIR`` set by the user is respected (then that caveat is theirs).
    """
    if os.environ.get("NUMBA_CACHE_DIR", "") not in ("", os.environ.get("WALKER_NUMBA_CACHE_DIR")):
        return  # the user's own choice
    pkg = Path(__file__).resolve().parent
    base = pkg / "__pycache__" / "numba"
    try:
        base.mkdir(parents=True, exist_ok=True)
        ok = os.access(base, os.W_OK)
    except OSError:
        ok = False
    if not ok:
        base = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "walker" / "numba"
        base.mkdir(parents=True, exist_ok=True)
    digest = kernel_sources_digest(pkg)
    for old in base.iterdir():  # caches of edited sources are never valid again
        if old.name != digest and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
    path = str(base / digest)
    os.environ["NUMBA_CACHE_DIR"] = os.environ["WALKER_NUMBA_CACHE_DIR"] = path  # workers inherit it
    numba = sys.modules.get("numba")
    if numba is not None:  # numba imported before walker: its config has read the environment already
        numba.config.CACHE_DIR = path


_kernel_cache()

#: public name -> (module, attribute)
_EXPORTS = {
    # builders and their handles
    "build_walker": ("walker.diagrams", "build_walker"),
    "build_fixed_trunk": ("walker.diagrams", "build_fixed_trunk"),
    "WalkerDiagram": ("walker.diagrams", "WalkerDiagram"),
    "FixedTrunkDiagram": ("walker.diagrams", "FixedTrunkDiagram"),
    "ControllerCore": ("walker.diagrams", "ControllerCore"),
    "loggable_outputs": ("walker.diagrams", "loggable_outputs"),
    "write_diagrams": ("walker.diagrams", "write_diagrams"),
    "build_fused_walker": ("walker.fused", "build_fused_walker"),
    "FusedWalkerDiagram": ("walker.fused", "FusedWalkerDiagram"),
    "MovementSchedule": ("walker.supraspinal.schedule", "MovementSchedule"),
    # walking
    "WalkScenario": ("walker.studies.walking", "WalkScenario"),
    "WalkResult": ("walker.studies.walking", "WalkResult"),
    "walk_scenario": ("walker.studies.walking", "walk_scenario"),
    "build_options": ("walker.studies.walking", "build_options"),
    "initial_options": ("walker.studies.walking", "initial_options"),
    "make_simulator": ("walker.studies.walking", "make_simulator"),
    "simulate_walk": ("walker.studies.walking", "simulate_walk"),
    "run_walk": ("walker.studies.walking", "run_walk"),
    "load_params_file": ("walker.studies.walking", "load_params_file"),
    "PARAM_SETS": ("walker.studies.walking", "PARAM_SETS"),
    "DEFAULT_PARAM_SET": ("walker.studies.walking", "DEFAULT_PARAM_SET"),
    "analyse_gait": ("walker.studies.gait_analysis", "analyse_gait"),
    "clinical_angles": ("walker.studies.gait_analysis", "clinical_angles"),
    "human_reference": ("walker.studies.human_reference", "human_reference"),
    "HumanReference": ("walker.studies.human_reference", "HumanReference"),
    "joint_nrmse": ("walker.studies.human_reference", "joint_nrmse"),
    # the other studies
    "ReachScenario": ("walker.studies.reaching", "ReachScenario"),
    "Movements": ("walker.studies.reaching", "Movements"),
    "simulate_reach": ("walker.studies.reaching", "simulate"),
    "run_reach": ("walker.studies.reaching", "run_study"),
    "PushScenario": ("walker.studies.push", "PushScenario"),
    "run_push": ("walker.studies.push", "run_push"),
    "RobustnessScenario": ("walker.studies.robustness", "RobustnessScenario"),
    "run_robustness": ("walker.studies.robustness", "run_robustness"),
    "tune": ("walker.tuning.run", "tune"),
    "TuneResult": ("walker.tuning.run", "TuneResult"),
    # parameters and scenarios
    "ControllerParams": ("walker.model.params", "ControllerParams"),
    "PARAM_NAMES": ("walker.model.params", "PARAM_NAMES"),
    "PARAM_BOUNDS": ("walker.model.params", "PARAM_BOUNDS"),
    "PARAM_GROUPS": ("walker.model.params", "PARAM_GROUPS"),
    "params_vector": ("walker.model.params", "params_vector"),
    "MUSCLE_NAMES": ("walker.model.params", "MUSCLE_NAMES"),
    "JOINT_NAMES": ("walker.model.params", "JOINT_NAMES"),
    "load_scenario": ("walker.model.scenario", "load_scenario"),
    "dump_scenario": ("walker.model.scenario", "dump_scenario"),
    "ScenarioError": ("walker.model.scenario", "ScenarioError"),
}

__all__ = sorted(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    try:
        module, attr = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'walker' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later look-ups skip this function
    return value


def __dir__():
    return __all__
