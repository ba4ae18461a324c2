"""Motion models: probabilistic movement primitives over the object-to-target trajectory."""

from taskverify.motion.basis import DEFAULT_OVERLAP, rbf_basis, rbf_basis_derivative, time_to_phase
from taskverify.motion.inference import OBSERVATION_VARIANCE
from taskverify.motion.promp import ProMP

__all__ = [
    "DEFAULT_OVERLAP",
    "OBSERVATION_VARIANCE",
    "ProMP",
    "rbf_basis",
    "rbf_basis_derivative",
    "time_to_phase",
]
