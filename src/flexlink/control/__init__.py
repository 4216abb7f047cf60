"""Controllers: the step protocol of the closed loop, velocity-form MPC with a dense QP (and the
closed-loop controller around it), ZOH discretisation, closed-loop poles."""

from flexlink.control.analysis import ClosedLoopPoles, closed_loop_matrix, closed_loop_poles
from flexlink.control.mpc import MPC, MPCStepInfo, augment_velocity_form, prediction_matrices
from flexlink.control.predictive import PredictiveController
from flexlink.control.protocol import (
    Controller,
    LinearController,
    LinearForm,
    ModelBasedController,
    linear_form,
)
from flexlink.control.qp import QP_SOLVERS, DenseQP, QPResult
from flexlink.control.settings import PAPER_OUTPUT_WEIGHTS, TERMINAL_OPTIONS, MPCSettings
from flexlink.dynamics.discretize import zoh_discretize

__all__ = [
    "MPC",
    "PAPER_OUTPUT_WEIGHTS",
    "QP_SOLVERS",
    "TERMINAL_OPTIONS",
    "ClosedLoopPoles",
    "Controller",
    "DenseQP",
    "LinearController",
    "LinearForm",
    "MPCSettings",
    "MPCStepInfo",
    "ModelBasedController",
    "PredictiveController",
    "QPResult",
    "augment_velocity_form",
    "closed_loop_matrix",
    "closed_loop_poles",
    "linear_form",
    "prediction_matrices",
    "zoh_discretize",
]
