"""Controllers: second-order laws (9), (10), active term (8), switching (Sec. III-C), (5).

The names are imported on first use (the laws and the controller load the compiled core):
importing :mod:`vsasfm.control.gains` or :mod:`vsasfm.control.limits`, as the configuration
does for its defaults, loads no numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_getattr

if TYPE_CHECKING:
    from .controller import ControlOutput, Diagnostics, SecondOrderController
    from .gains import ActiveTerm, EstimationAwareSwitch, Gains, ImageBounds
    from .laws import (
        TaskKinematics,
        active_term,
        alignment,
        classical_law,
        first_order_law,
        norm_jacobian,
        norm_law,
        norm_pinv_projector,
        r_active,
        r_align,
        r_blend,
        task_kinematics,
    )
    from .switching import Phase, SwitchingStrategy, switching_lambda
    from .velocity import (
        STRATEGIES,
        VelocityDiagnostics,
        VelocityLawParams,
        active_velocity_term,
        sigma2_quadratic_form,
        velocity_norm_law,
    )

_LAZY = {
    "ControlOutput": "controller",
    "Diagnostics": "controller",
    "SecondOrderController": "controller",
    "ActiveTerm": "gains",
    "EstimationAwareSwitch": "gains",
    "Gains": "gains",
    "ImageBounds": "gains",
    "TaskKinematics": "laws",
    "active_term": "laws",
    "alignment": "laws",
    "classical_law": "laws",
    "first_order_law": "laws",
    "norm_jacobian": "laws",
    "norm_law": "laws",
    "norm_pinv_projector": "laws",
    "r_active": "laws",
    "r_align": "laws",
    "r_blend": "laws",
    "task_kinematics": "laws",
    "Phase": "switching",
    "SwitchingStrategy": "switching",
    "switching_lambda": "switching",
    "STRATEGIES": "velocity",
    "VelocityDiagnostics": "velocity",
    "VelocityLawParams": "velocity",
    "active_velocity_term": "velocity",
    "sigma2_quadratic_form": "velocity",
    "velocity_norm_law": "velocity",
}

__all__ = [
    "STRATEGIES",
    "VelocityDiagnostics",
    "VelocityLawParams",
    "active_velocity_term",
    "sigma2_quadratic_form",
    "velocity_norm_law",
    "ActiveTerm",
    "ControlOutput",
    "Diagnostics",
    "EstimationAwareSwitch",
    "Gains",
    "ImageBounds",
    "Phase",
    "SecondOrderController",
    "SwitchingStrategy",
    "TaskKinematics",
    "active_term",
    "alignment",
    "classical_law",
    "first_order_law",
    "norm_jacobian",
    "norm_law",
    "norm_pinv_projector",
    "r_active",
    "r_align",
    "r_blend",
    "switching_lambda",
    "task_kinematics",
]


__getattr__ = lazy_getattr(__name__, _LAZY)


def __dir__() -> list[str]:
    return sorted(__all__)
