"""Human gait reference curves: the one loader (walking comparison, figures, tuning's tracking term).

Two references ship in ``walker/model/data/`` (sources and licences in its ``README.md``):

* ``fukuchi2018`` (**default**) -- ``human_gait_fukuchi2018.csv``: 24 healthy young adults walking on a
  treadmill at their comfortable speed (1.24 ± 0.15 m/s), mean and SD across participants of hip
  flexion, hip adduction, knee flexion and ankle dorsiflexion at 0..100 % of the gait cycle (101
  points, heel strike at 0), degrees. Fukuchi, Fukuchi & Duarte (2018) PeerJ 6:e4640,
  doi:10.7717/peerj.4640; data doi:10.6084/m9.figshare.5722711; CC BY 4.0. It is the default because
  it is the paper's own source (Fig. 2 compares with the same 24 young participants of this dataset,
  overground; the shipped curves are their comfortable-speed treadmill trial T05), it has all four
  joints the paper reports (hip adduction included) and an SD for each point.
* ``myoassist`` -- ``human_gait_myoassist.csv``: the MyoAssist mean curves (Apache-2.0; study, N and
  SD undocumented), 100 rows at 0..99 % in the Geyer convention [rad]; sagittal joints only (no hip
  adduction), no SD. Kept as a named option for comparison with earlier results.

Every curve is returned in the clinical convention of :mod:`walker.studies.gait_analysis`
(flexion, adduction, dorsiflexion positive; degrees) on the 101-point cycle 0..100 %; a
100-row reference is closed by repeating its first row at 100 %. The signs of the Fukuchi curves
were checked against the data: hip adduction peaks positive in loading response (+5.7° at 17 %)
and is negative in swing (−7.5° at 66 %), the knee flexes to 62° at 74 %, the ankle plantarflexes
to −13.6° at push-off (65 %).

The joint nRMSE of a model's mean cycle ``m`` against a reference mean ``h`` (paper Fig. 2) is
:func:`walker.studies.analysis.joint_nrmse` over the 101 points:

.. math::

    \\mathrm{nRMSE} = \\frac{\\sqrt{\\tfrac1{101}\\sum_k (m_k - h_k)^2}}{\\max_k h_k - \\min_k h_k}
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..model.params import DATA_DIR
from . import analysis

#: clinical joint-angle names, in the order of the left leg's Geyer joints (hip pitch, hip roll, knee, ankle)
CLINICAL = ("hip_flexion", "hip_adduction", "knee_flexion", "ankle_dorsiflexion")
#: the references :func:`human_reference` knows
REFERENCES = ("fukuchi2018", "myoassist")
#: the reference of the walking comparison unless a scenario says otherwise
DEFAULT_REFERENCE = "fukuchi2018"

#: clinical angle [deg] = OFFSET - Geyer angle [deg] for every joint (MODEL_SPEC App. C; hip roll is
#: abduction-positive in the model, so adduction = −qHR)
_GEYER_OFFSET_DEG = {"hip_flexion": 180.0, "hip_adduction": 0.0, "knee_flexion": 180.0, "ankle_dorsiflexion": 90.0}

_FILES = {"fukuchi2018": "human_gait_fukuchi2018.csv", "myoassist": "human_gait_myoassist.csv"}
_CITATION = {
    "fukuchi2018": ("Fukuchi CA, Fukuchi RK, Duarte M (2018) A public dataset of overground and treadmill walking "
                    "kinematics and kinetics in healthy individuals. PeerJ 6:e4640, doi:10.7717/peerj.4640; data "
                    "doi:10.6084/m9.figshare.5722711 (CC BY 4.0): young adults (N = 24), treadmill, comfortable "
                    "speed (trial T05), left/right averaged, mean and SD across participants"),
    "myoassist": ("MyoAssist reference kinematics (neumovelab/myoassist, ctrl_optim/optim/ref_data/, Apache-2.0): "
                  "mean curves only, study and N undocumented"),
}


@dataclass(frozen=True)
class HumanReference:
    """One human reference over the gait cycle, clinical convention [deg].

    ``percent`` (101,) 0..100 % from heel strike; ``mean`` and ``sd`` map the joints the reference
    has (a subset of :data:`CLINICAL`, in that order) to (101,) arrays; ``sd`` is empty for a
    mean-only reference. ``speed_m_s`` is (mean, SD) of the participants' walking speed, if known.
    """

    name: str
    percent: np.ndarray
    mean: dict
    sd: dict
    citation: str
    speed_m_s: tuple | None = None

    @property
    def joints(self) -> tuple:
        return tuple(k for k in CLINICAL if k in self.mean)

    def geyer_stride(self) -> np.ndarray:
        """(100, n_joints) mean curves at 0..99 % of the stride in the Geyer convention [rad], for
        :data:`joints` in order (columns of the left leg's q8: :meth:`q_columns`)."""
        return np.column_stack([np.radians(_GEYER_OFFSET_DEG[k] - self.mean[k][:100]) for k in self.joints])

    def q_columns(self) -> list:
        """Indices of :data:`joints` in a leg's Geyer 4-vector (hip pitch, hip roll, knee, ankle)."""
        return [CLINICAL.index(k) for k in self.joints]


def _frozen(a) -> np.ndarray:
    a = np.array(a, float)
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=None)
def human_reference(name: str = DEFAULT_REFERENCE) -> HumanReference:
    """The reference ``name`` (one of :data:`REFERENCES`), read once from ``walker/model/data/``."""
    if name not in REFERENCES:
        raise ValueError(f"human_reference = {name!r} is not a known human reference; choose one of {', '.join(REFERENCES)}")
    path = DATA_DIR / _FILES[name]
    pct = np.linspace(0.0, 100.0, 101)
    if name == "fukuchi2018":
        d = np.genfromtxt(path, delimiter=",", names=True)
        if len(d) != 101 or not np.allclose(d["percent"], pct):
            raise ValueError(f"{path}: expected 101 rows at 0..100 % of the gait cycle")
        mean = {k: _frozen(d[f"{k}_mean"]) for k in CLINICAL}
        sd = {k: _frozen(d[f"{k}_sd"]) for k in CLINICAL}
        return HumanReference(name, _frozen(pct), mean, sd, _CITATION[name], speed_m_s=(1.24, 0.15))
    # MyoAssist: 100 rows 0..99 %, Geyer convention [rad]: trunk, hip, knee, ankle, other leg
    d = np.loadtxt(path, delimiter=",")
    d = np.vstack([d, d[:1]])
    mean = {k: _frozen(_GEYER_OFFSET_DEG[k] - np.degrees(d[:, col])) for k, col in
            (("hip_flexion", 1), ("knee_flexion", 2), ("ankle_dorsiflexion", 3))}
    return HumanReference(name, _frozen(pct), mean, {}, _CITATION[name])


def joint_nrmse(model_mean: dict, reference: HumanReference) -> dict:
    """``{joint: nRMSE}`` of a model's mean cycle (joint -> (101,) deg at 0..100 %) against the
    reference mean, for every joint of :data:`CLINICAL`; ``None`` where the reference lacks it."""
    out = {}
    for k in CLINICAL:
        if k in reference.mean:
            out[k] = float(analysis.joint_nrmse(np.asarray(model_mean[k], float)[:, None], reference.mean[k][:, None])[0])
        else:
            out[k] = None
    return out


__all__ = ["CLINICAL", "REFERENCES", "DEFAULT_REFERENCE", "HumanReference", "human_reference", "joint_nrmse"]
