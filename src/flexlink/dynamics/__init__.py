"""ERLS dynamics: the nonlinear model, its exact linearisation, and modal analysis.

Compiled code elsewhere (integrators, benchmarks) calls the model's numba kernels through
:mod:`flexlink.dynamics.compiled`.
"""

from flexlink.dynamics.dofs import DofMap, build_dof_map
from flexlink.dynamics.linear_model import LinearModel, default_outputs, linearize_model
from flexlink.dynamics.modal import CONDITIONS, ModalResult, modal_analysis
from flexlink.dynamics.model import ERLSModel, Observable

__all__ = [
    "CONDITIONS",
    "DofMap",
    "ERLSModel",
    "LinearModel",
    "ModalResult",
    "Observable",
    "build_dof_map",
    "default_outputs",
    "linearize_model",
    "modal_analysis",
]
