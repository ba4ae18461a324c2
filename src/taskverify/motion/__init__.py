"""Motion models: probabilistic movement primitives over the object-to-target trajectory."""

from taskverify.motion.promp import (
    DEFAULT_OVERLAP,
    OBSERVATION_VARIANCE,
    ProMP,
    rbf_basis,
    rbf_basis_derivative,
    time_to_phase,
)

__all__ = [
    "DEFAULT_OVERLAP",
    "OBSERVATION_VARIANCE",
    "ProMP",
    "rbf_basis",
    "rbf_basis_derivative",
    "time_to_phase",
]
