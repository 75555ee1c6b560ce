"""Visual features. Point features ([P] Eq. (1), (4)) live in :mod:`.points`."""

from .points import (
    f_m,
    f_u,
    feature_rates,
    interaction_matrix,
    interaction_matrix_dot,
    jacobian_s,
    jacobian_v,
    omega,
    omega_block,
    project,
    sigma2,
)

__all__ = [
    "f_m",
    "f_u",
    "feature_rates",
    "interaction_matrix",
    "interaction_matrix_dot",
    "jacobian_s",
    "jacobian_v",
    "omega",
    "omega_block",
    "project",
    "sigma2",
]
