"""Model predictive control in velocity form (paper eq. 1; L. Wang 2009, ch. 1-3).

Prediction model: the discrete-time linear model ``x(k+1) = A x(k) + B w(k)``, ``z = C x`` (the
controlled outputs), rewritten with an embedded integrator on the augmented state
``x_a(k) = [Δx(k); z(k)]``:

.. math::

    A_a = \\begin{bmatrix} A & 0 \\\\ C A & I \\end{bmatrix},\\quad
    B_a = \\begin{bmatrix} B \\\\ C B \\end{bmatrix},\\quad
    C_a = \\begin{bmatrix} 0 & I \\end{bmatrix}.

Over the horizon ``Z = F x_a + Φ ΔU`` with ``Z = [z(k+1); …; z(k+Hp)]`` and
``ΔU = [Δw(k); …; Δw(k+Hc−1)]``. The cost of eq. 1,
``(R_s − Z)ᵀ Q̄ (R_s − Z) + ΔUᵀ R̄ ΔU``, gives the dense QP

.. math::

    \\min_{ΔU} \\tfrac12 ΔU^T H ΔU + f^T ΔU,\\quad H = Φ^T Q̄ Φ + R̄,\\quad
    f = K_x x_a − K_r R_s,\\; K_x = Φ^T Q̄ F,\\; K_r = Φ^T Q̄,

(the factor 2 dropped), with the increment bounds as simple bounds on ``ΔU`` and the input bounds
``w_min − w(k−1) ≤ L ΔU ≤ w_max − w(k−1)``, ``L`` block lower-triangular ones. ``H``, ``K_x``,
``K_r``, ``L`` and the solver's factorisation are built in :meth:`MPC.set_model`; a step only forms
``x_a``, ``f`` and the bound vectors. The velocity form makes the controller offset-free for
constant disturbances and insensitive to the affine term of a linearisation (it cancels in ``Δx``).

**Riccati terminal cost** (``terminal="riccati"``): the last step's output cost becomes
``(x_a(k+Hp) − x_a*)ᵀ P (x_a(k+Hp) − x_a*)``, ``P`` the cost-to-go of the unconstrained problem
over a long horizon (:func:`~flexlink.control.riccati.riccati_doubling`), a remedy for a horizon
short against the structure's periods. Its reference ``x_a* = [Δx*; r(k+Hp)]`` holds the state
increment the plan asks for at the end of the horizon, ``Δx* = T R_s`` with the map ``T`` of
:meth:`MPC.set_model` (:func:`planned_increment_map` for the project's state layout); without a
map ``Δx* = 0``, which is right only at rest and drags a moving reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexlink.control._kernels import apply_increment, condensed_model, qp_vectors
from flexlink.control.qp import DenseQP, QPMatrices, factor_qp
from flexlink.control.riccati import riccati_doubling
from flexlink.control.settings import MPCSettings
from flexlink.errors import ConfigurationError, ParameterError, SimulationError

__all__ = [
    "MPC",
    "TERMINAL_DOUBLINGS",
    "MPCStepInfo",
    "PreparedModel",
    "augment_velocity_form",
    "planned_increment_map",
    "prediction_matrices",
]

TERMINAL_DOUBLINGS = 12
"""Doublings of the Riccati terminal cost's horizon: 2¹² = 4096 samples (4 s at 1 kHz), long
against the structure's slowest decay; it stops earlier where the cost settles."""
TERMINAL_TOLERANCE = 1e-12
"""Relative change of the Riccati terminal cost at which its doubling stops."""


@dataclass(frozen=True, slots=True)
class MPCStepInfo:
    """What one :meth:`MPC.step` did.

    Attributes
    ----------
    status : str
        ``"optimal"`` (QP solved), ``"unconstrained"`` (no finite bound: closed-form gain used),
        ``"failed"`` (no solver succeeded: safe fallback applied) or ``"invalid_input"``
        (non-finite estimate or reference: safe fallback applied).
    solver : str
        Solver that produced the input (``"daqp"``, ``"quadprog"``, ``"closed_form"`` or
        ``"fallback"``).
    iterations : int
        Active-set iterations of the successful solve (0 otherwise).
    solve_time_s : float
        Time spent in the QP solver(s), seconds.
    fallback_used : bool
        True when the safe fallback (previous input, saturated) was applied.
    solver_time_s : float
        Time the QP solver itself reports for the solve (daqp's own timer, without the call
        overhead); NaN when not reported.
    """

    status: str
    solver: str
    iterations: int
    solve_time_s: float
    fallback_used: bool
    solver_time_s: float = float("nan")


@dataclass(frozen=True)
class PreparedModel:
    """QP matrices of one prediction model, built by :meth:`MPC.prepare_model`.

    Its ``qp`` carries a solver workspace already set up with ``H``: apply a prepared model to
    one controller only (a second use sets the solver up again).
    """

    C: np.ndarray
    H: np.ndarray
    H_chol: np.ndarray
    Kx: np.ndarray
    Kr: np.ndarray
    Kx0: np.ndarray
    Kr0: np.ndarray
    nx: int
    nu: int
    nz: int
    w_min: np.ndarray
    w_max: np.ndarray
    dw_max: np.ndarray
    qp: QPMatrices


def augment_velocity_form(
    A: np.ndarray, B: np.ndarray, C: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return the velocity-form (embedded-integrator) model ``(A_a, B_a, C_a)`` of ``(A, B, C)``.

    Parameters
    ----------
    A, B, C : numpy.ndarray
        Discrete-time model matrices, shapes (n_x, n_x), (n_x, n_u), (n_z, n_x).

    Returns
    -------
    tuple of numpy.ndarray
        ``A_a`` (n_a × n_a), ``B_a`` (n_a × n_u), ``C_a`` (n_z × n_a) with ``n_a = n_x + n_z``.
    """
    nx, nz = A.shape[0], C.shape[0]
    Aa = np.zeros((nx + nz, nx + nz))
    Aa[:nx, :nx] = A
    Aa[nx:, :nx] = C @ A
    Aa[nx:, nx:] = np.eye(nz)
    Ba = np.vstack([B, C @ B])
    Ca = np.hstack([np.zeros((nz, nx)), np.eye(nz)])
    return Aa, Ba, Ca


def prediction_matrices(
    Aa: np.ndarray, Ba: np.ndarray, Ca: np.ndarray, Hp: int, Hc: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(F, Φ, Γ)`` of the augmented model over the horizons.

    ``Z = F x_a + Φ ΔU`` stacks the outputs ``z(k+1..k+Hp)``, and
    ``x_a(k+Hp) = A_a^Hp x_a + Γ ΔU`` is the augmented state at the end of the horizon.

    Parameters
    ----------
    Aa, Ba, Ca : numpy.ndarray
        Augmented model (see :func:`augment_velocity_form`).
    Hp, Hc : int
        Prediction and control horizons, ``1 ≤ Hc ≤ Hp``.

    Returns
    -------
    tuple of numpy.ndarray
        ``F`` (Hp·n_z × n_a), ``Φ`` (Hp·n_z × Hc·n_u), ``Γ`` (n_a × Hc·n_u).
    """
    na, nu = Ba.shape
    nz = Ca.shape[0]
    F = np.empty((Hp * nz, na))
    Phi = np.zeros((Hp * nz, Hc * nu))
    powers_B = [Ba]  # A_a^l B_a, l = 0..Hp-1
    for _ in range(Hp - 1):
        powers_B.append(Aa @ powers_B[-1])
    markov = [Ca @ P for P in powers_B]  # C_a A_a^l B_a
    rows = Ca
    for i in range(Hp):
        rows = rows @ Aa  # C_a A_a^(i+1): n_z rows, cheaper than propagating A_a^i itself
        F[i * nz : (i + 1) * nz] = rows
        for j in range(min(i + 1, Hc)):
            Phi[i * nz : (i + 1) * nz, j * nu : (j + 1) * nu] = markov[i - j]
    Gamma = np.hstack([powers_B[Hp - 1 - j] for j in range(Hc)])
    return F, Phi, Gamma


def planned_increment_map(
    n_u: int, n_q: int, Hp: int, n_z: int, Ts: float, n_extra: int = 0
) -> np.ndarray:
    """The map ``T`` from the stacked reference to the plan's state increment at ``k+Hp``.

    For the state layout ``x = [u, q, u̇, q̇]`` (``n_u`` elastic coordinates, ``n_q`` crank
    angles; then ``n_extra`` states, e.g. an input filter's) whose first ``n_q`` controlled
    outputs follow the planned crank angles: ``Δq* = r(k+Hp) − r(k+Hp−1)`` and
    ``Δq̇* = (r(k+Hp) − 2 r(k+Hp−1) + r(k+Hp−2)) / Ts`` from the reference rows. The elastic
    increments are taken as zero: the bending along a plan changes slowly against ``Ts``.

    Returns
    -------
    numpy.ndarray
        ``T``, shape (2 (n_u + n_q) + n_extra, Hp · n_z), with ``Δx* = T R_s``.

    Raises
    ------
    ParameterError
        ``Hp < 3`` (the rate increment needs three reference rows) or ``n_z < n_q``.
    """
    if Hp < 3:
        raise ParameterError(f"a terminal state reference needs Hp >= 3, got Hp = {Hp}")
    if n_z < n_q:
        raise ParameterError(f"the first {n_q} outputs must be the crank angles, got n_z = {n_z}")
    n_x = 2 * (n_u + n_q) + n_extra
    T = np.zeros((n_x, Hp * n_z))
    last, before, second = ((Hp - i) * n_z for i in (1, 2, 3))
    for j in range(n_q):
        q, q_dot = n_u + j, 2 * n_u + n_q + j
        T[q, last + j], T[q, before + j] = 1.0, -1.0
        T[q_dot, last + j], T[q_dot, before + j], T[q_dot, second + j] = 1 / Ts, -2 / Ts, 1 / Ts
    return T


def _terminal_cost(
    Aa: np.ndarray, Ba: np.ndarray, Ca: np.ndarray, q: np.ndarray, r: np.ndarray
) -> np.ndarray:
    """``P`` of the Riccati terminal cost: the augmented model's long-horizon cost-to-go."""
    Qa = Ca.T @ (q[:, None] * Ca)
    P = riccati_doubling(Aa, Ba, Qa, np.diag(r), TERMINAL_DOUBLINGS, TERMINAL_TOLERANCE)
    if not np.all(np.isfinite(P)):
        raise SimulationError("terminal='riccati': the Riccati cost is not finite")
    return P


class MPC:
    """Velocity-form linear MPC with input and input-rate bounds (paper eq. 1).

    Parameters
    ----------
    settings : MPCSettings
        Horizons, weights, bounds, terminal cost and solver.
    A, B, C : numpy.ndarray, optional
        Discrete-time prediction model; if given, :meth:`set_model` is called.

    Notes
    -----
    Step order in a loop: ``reset(w0)`` once, then per sample ``w, info = step(x_hat, r)``.
    The controller keeps only the previous state estimate (for ``Δx``) and the previous input
    (for ``Δw`` and the bounds); the caller records the history.

    **First step.** After :meth:`reset` without ``x_prev``, the first step uses ``Δx = 0``, i.e.
    the plant is taken to be at rest (in steady state) at the first sample.

    **Safe fallback.** If the estimate or reference is not finite, or no solver succeeds (daqp,
    then quadprog if ``retry_with_quadprog``), the previous input saturated to ``[w_min, w_max]``
    is applied (``Δw = 0``, feasible for every rate bound), :attr:`failures` is incremented and
    the step returns normally. The state estimate is still stored, so the next ``Δx`` is right.

    Since ``reset`` requires ``w_min ≤ w0 ≤ w_max`` and each applied input is clipped to the
    bounds, ``ΔU = 0`` is always feasible: the QP cannot be infeasible by construction.
    """

    def __init__(
        self,
        settings: MPCSettings,
        A: np.ndarray | None = None,
        B: np.ndarray | None = None,
        C: np.ndarray | None = None,
    ) -> None:
        if not isinstance(settings, MPCSettings):
            raise ConfigurationError(f"settings must be an MPCSettings, got {type(settings)!r}")
        self.settings = settings
        self._ready = False
        self._failures = 0
        self._qp: DenseQP | None = None
        self.nx = self.nu = self.nz = 0
        if A is not None or B is not None or C is not None:
            if A is None or B is None or C is None:
                raise ParameterError("A, B and C must be given together (or none of them)")
            self.set_model(A, B, C)

    # ------------------------------------------------------------------ properties
    @property
    def failures(self) -> int:
        """Number of steps since the last reset that applied the safe fallback."""
        return self._failures

    @property
    def previous_input(self) -> np.ndarray:
        """The input applied at the last step (or ``w0`` after a reset), a copy."""
        return self._w_prev.copy()

    @property
    def first_move_gains(self) -> tuple[np.ndarray, np.ndarray]:
        """``(K_x, K_r)`` of the unconstrained first move ``Δw(k) = K_r R_s − K_x x_a`` (copies).

        ``x_a = [Δx(k); z(k)]`` and ``R_s`` the stacked reference ``r(k+1..k+Hp)``.
        """
        self._require_model()
        return self._Kx0.copy(), self._Kr0.copy()

    @property
    def output_matrix(self) -> np.ndarray:
        """The controlled-output matrix ``C`` of the current model (a copy)."""
        self._require_model()
        return self._C.copy()

    @property
    def hessian(self) -> np.ndarray:
        """The QP Hessian ``H`` of the current model (a copy)."""
        self._require_model()
        return self._H.copy()

    # ------------------------------------------------------------------ model
    def set_model(
        self,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        terminal_reference: np.ndarray | None = None,
    ) -> None:
        """Set the discrete-time prediction model and rebuild the QP matrices.

        Equivalent to ``set_prepared(prepare_model(A, B, C, terminal_reference))``.

        Parameters
        ----------
        A : numpy.ndarray
            State matrix (n_x × n_x) of ``x(k+1) = A x(k) + B w(k)``.
        B : numpy.ndarray
            Input matrix (n_x × n_u).
        C : numpy.ndarray
            Controlled-output matrix (n_z × n_x), ``z = C x``.
        terminal_reference : numpy.ndarray, optional
            With ``terminal="riccati"``: the map ``T`` (n_x × Hp·n_z) from the stacked
            reference to the state increment the plan asks for at ``k+Hp``
            (:func:`planned_increment_map`). Default: none, the horizon ends at rest.

        Raises
        ------
        ParameterError
            Wrong shapes, non-finite entries, or a Hessian that is not positive definite.
        ConfigurationError
            The settings' vectors do not match ``n_z`` or ``n_u``, or the dimensions changed
            from the previous model.
        SimulationError
            ``terminal="riccati"`` and the Riccati cost is not finite.
        """
        self.set_prepared(self.prepare_model(A, B, C, terminal_reference))

    def prepare_model(
        self,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        terminal_reference: np.ndarray | None = None,
    ) -> PreparedModel:
        """Build the QP matrices of a model without changing the controller (thread-safe).

        The result is applied with :meth:`set_prepared`; raises as :meth:`set_model`.
        """
        A, B, C = (np.array(M, dtype=float, ndmin=2) for M in (A, B, C))
        nx = A.shape[0]
        if A.shape != (nx, nx):
            raise ParameterError(f"A must be square, got shape {A.shape}")
        if B.shape[0] != nx or C.shape[1] != nx:
            raise ParameterError(
                f"B must have {nx} rows and C {nx} columns, got shapes {B.shape} and {C.shape}"
            )
        for name, M in (("A", A), ("B", B), ("C", C)):
            if not np.all(np.isfinite(M)):
                raise ParameterError(f"{name} must be finite")
        nu, nz = B.shape[1], C.shape[0]
        self._check_dimensions(nx, nu, nz)
        s = self.settings
        if terminal_reference is not None and terminal_reference.shape != (nx, s.Hp * nz):
            raise ParameterError(
                f"terminal_reference must have shape (n_x, Hp·n_z) = ({nx}, {s.Hp * nz}), "
                f"got {terminal_reference.shape}"
            )
        q = s.output_vector(nz)
        r, w_min, w_max, dw_max = s.input_vectors(nu)
        Hp, Hc = s.Hp, s.Hc
        Aa, Ba, Ca = augment_velocity_form(A, B, C)
        qbar = np.tile(q, Hp)
        if s.terminal == "output":
            qbar[-nz:] *= s.terminal_factor
        elif s.terminal == "riccati":
            qbar[-nz:] = 0.0
        # compiled and GIL-free: this runs in the loop's worker thread
        F, Phi, Gamma, H, Kx = condensed_model(Aa, Ba, Ca, Hp, Hc, qbar, np.tile(r, Hc))
        Kr = (qbar[:, None] * Phi).T.copy()
        if s.terminal == "riccati":
            P = s.terminal_factor * _terminal_cost(Aa, Ba, Ca, q, r)
            GP = Gamma.T @ P
            H += GP @ Gamma
            Kx += GP @ np.linalg.matrix_power(Aa, Hp)
            Kr[:, -nz:] += GP[:, nx:]
            if terminal_reference is not None:
                Kr += GP[:, :nx] @ terminal_reference
        H = 0.5 * (H + H.T)
        try:
            H_chol = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            raise ParameterError(
                "the MPC Hessian is not positive definite for this model: use input_weights > 0"
            ) from None

        n = Hc * nu
        finite_w = np.isfinite(w_min).any() or np.isfinite(w_max).any()
        L = np.kron(np.tril(np.ones((Hc, Hc))), np.eye(nu)) if finite_w else np.zeros((0, n))
        return PreparedModel(
            C=C, H=H, Kx=Kx, Kr=Kr,
            H_chol=H_chol,
            qp=factor_qp(H, L, H_chol, s.solver, s.max_iterations),
            Kx0=scipy.linalg.cho_solve((H_chol, True), Kx)[:nu].copy(),
            Kr0=scipy.linalg.cho_solve((H_chol, True), Kr)[:nu].copy(),
            nx=nx, nu=nu, nz=nz, w_min=w_min, w_max=w_max, dw_max=dw_max,
        )  # fmt: skip

    def set_prepared(self, prepared: PreparedModel) -> None:
        """Apply a model built by :meth:`prepare_model` (cheap: no factorisation, no allocation)."""
        p = prepared
        s = self.settings
        self._check_dimensions(p.nx, p.nu, p.nz)
        if not self._ready or self._qp is None or self._qp.solver != s.solver:
            self._allocate(p)
        self._qp.use(p.qp)
        self.nx, self.nu, self.nz = p.nx, p.nu, p.nz
        self._C = p.C
        self._H, self._Kx, self._Kr = p.H, p.Kx, p.Kr
        # first move of the unconstrained optimum: Δw(k) = −(H⁻¹ f)[:n_u]
        self._Kx0, self._Kr0 = p.Kx0, p.Kr0
        if not self._ready:
            self._ready = True
            self.reset()

    def _allocate(self, p: PreparedModel) -> None:
        """The QP object and the per-step buffers; they depend on the dimensions only."""
        s = self.settings
        nu, Hc = p.nu, s.Hc
        n = Hc * nu
        w_min, w_max, dw_max = p.w_min, p.w_max, p.dw_max
        finite_w = np.isfinite(w_min).any() or np.isfinite(w_max).any()
        self._constrained = finite_w or bool(np.isfinite(dw_max).any())
        m = n if finite_w else 0
        self._qp = DenseQP(n, m, s.solver, max_iterations=s.max_iterations)
        self._w_min, self._w_max, self._dw_max = w_min, w_max, dw_max
        # stacked bounds [ΔU; L ΔU]: the increment rows are constant, a step writes the rest
        self._lower = np.empty(n + m)
        self._upper = np.empty(n + m)
        self._lower[:n] = np.tile(-dw_max, Hc)
        self._upper[:n] = np.tile(dw_max, Hc)
        self._wmin_t = np.tile(w_min, Hc) if m else np.empty(0)
        self._wmax_t = np.tile(w_max, Hc) if m else np.empty(0)
        self._xa = np.zeros(p.nx + p.nz)
        self._f = np.empty(n)
        self._f0 = np.empty(nu)
        self._w_new = np.empty(nu)
        # compile (or load) the step's kernels now rather than in the first step
        x0, r0 = np.zeros(p.nx), np.zeros(s.Hp * p.nz)
        qp_vectors(x0, x0, False, p.C, p.Kx, p.Kr, r0, self._f0, self._wmin_t, self._wmax_t,
                   self._xa, self._f, self._lower, self._upper)  # fmt: skip
        apply_increment(self._f0, self._f0, dw_max, w_min, w_max, self._w_new)

    def _check_dimensions(self, nx: int, nu: int, nz: int) -> None:
        if self._ready and (nx, nu, nz) != (self.nx, self.nu, self.nz):
            raise ConfigurationError(
                f"model dimensions changed from (n_x, n_u, n_z) = {(self.nx, self.nu, self.nz)} "
                f"to {(nx, nu, nz)}; create a new MPC instead"
            )

    def _require_model(self) -> None:
        if not self._ready:
            raise ConfigurationError("MPC.set_model(A, B, C) must be called before use")

    # ------------------------------------------------------------------ run
    def reset(self, w0: np.ndarray | None = None, x_prev: np.ndarray | None = None) -> None:
        """Forget the past: set the previous input and (optionally) the previous state estimate.

        Parameters
        ----------
        w0 : numpy.ndarray, optional
            Input applied before the first step (default zeros, clipped into the bounds).
            Must satisfy ``w_min ≤ w0 ≤ w_max``.
        x_prev : numpy.ndarray, optional
            State estimate of the sample before the first step; default: none, so the first step
            uses ``Δx = 0``.

        Raises
        ------
        ParameterError
            ``w0`` or ``x_prev`` has the wrong size, is not finite, or ``w0`` is out of bounds.
        """
        self._require_model()
        if w0 is None:
            w = np.clip(np.zeros(self.nu), self._w_min, self._w_max)
        else:
            w = np.array(w0, dtype=float).reshape(-1)
            if w.size != self.nu or not np.all(np.isfinite(w)):
                raise ParameterError(f"w0 must be {self.nu} finite numbers, got {w0!r}")
            if np.any(w < self._w_min) or np.any(w > self._w_max):
                raise ParameterError(
                    f"w0 must lie within [w_min, w_max] = [{self._w_min.tolist()}, "
                    f"{self._w_max.tolist()}], got {w.tolist()}"
                )
        self._w_prev = w
        if x_prev is None:
            self._x_prev: np.ndarray | None = None
        else:
            xp = np.array(x_prev, dtype=float).reshape(-1)
            if xp.size != self.nx or not np.all(np.isfinite(xp)):
                raise ParameterError(f"x_prev must be {self.nx} finite numbers")
            self._x_prev = xp
        self._failures = 0

    def step(self, x_hat: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, MPCStepInfo]:
        """Compute the input for this sample.

        Parameters
        ----------
        x_hat : numpy.ndarray
            Current state estimate, shape (n_x,).
        reference : numpy.ndarray
            Output reference over the horizon, shape (Hp, n_z): row ``i−1`` is ``r(k+i)``.
            A shape (n_z,) array is held constant over the horizon.

        Returns
        -------
        w : numpy.ndarray
            Input to apply, shape (n_u,), within ``[w_min, w_max]`` and the rate bound.
        info : MPCStepInfo
            Solver status, iterations, solve time and whether the fallback was used.

        Raises
        ------
        ConfigurationError
            No model has been set.
        ParameterError
            ``x_hat`` or ``reference`` has the wrong shape (non-finite values do not raise: they
            trigger the safe fallback).
        """
        self._require_model()
        x = np.asarray(x_hat, dtype=float)
        if x.shape != (self.nx,):
            raise ParameterError(f"x_hat must have shape ({self.nx},), got {x.shape}")
        ref = np.asarray(reference, dtype=float)
        Hp, nz = self.settings.Hp, self.nz
        if ref.shape == (nz,):
            ref = np.broadcast_to(ref, (Hp, nz))
        elif ref.shape != (Hp, nz):
            raise ParameterError(
                f"reference must have shape (Hp, n_z) = ({Hp}, {nz}) or ({nz},), got {ref.shape}"
            )
        r_flat = ref.reshape(-1)
        has_prev = self._x_prev is not None
        x_prev = self._x_prev if has_prev else x
        w_prev, wmin_t, wmax_t, xa = self._w_prev, self._wmin_t, self._wmax_t, self._xa
        if not self._constrained:
            f0 = self._f0
            ok = qp_vectors(
                x, x_prev, has_prev, self._C, self._Kx0, self._Kr0, r_flat, w_prev, wmin_t,
                wmax_t, xa, f0, f0, f0,
            )  # fmt: skip
            if not ok:
                return self._fallback(x, "invalid_input", 0.0)
            info = MPCStepInfo("unconstrained", "closed_form", 0, 0.0, False)
            return self._apply(x, -f0), info

        f, lower, upper = self._f, self._lower, self._upper
        ok = qp_vectors(
            x, x_prev, has_prev, self._C, self._Kx, self._Kr, r_flat, w_prev, wmin_t, wmax_t,
            xa, f, lower, upper,
        )  # fmt: skip
        if not ok:
            return self._fallback(x, "invalid_input", 0.0)
        res = self._qp.solve_stacked(f, lower, upper)
        t_solve, t_solver = res.solve_time_s, res.solver_time_s
        if not res.success and self.settings.retry_with_quadprog and res.solver != "quadprog":
            res = self._qp.solve_stacked(f, lower, upper, solver="quadprog")
            t_solve += res.solve_time_s
            t_solver = float("nan")
        if not res.success or not np.all(np.isfinite(res.x)):
            return self._fallback(x, "failed", t_solve)
        info = MPCStepInfo("optimal", res.solver, res.iterations, t_solve, False, t_solver)
        return self._apply(x, res.x), info

    def _apply(self, x: np.ndarray, dw: np.ndarray) -> np.ndarray:
        """Clip the first increment to the bounds, store the new previous values, return ``w``."""
        w = self._w_new
        apply_increment(self._w_prev, dw, self._dw_max, self._w_min, self._w_max, w)
        self._w_new, self._w_prev = self._w_prev, w
        if self._x_prev is None:
            self._x_prev = x.copy()
        else:
            self._x_prev[:] = x
        return w.copy()

    def _fallback(
        self, x: np.ndarray, status: str, t_solve: float
    ) -> tuple[np.ndarray, MPCStepInfo]:
        self._failures += 1
        w = np.clip(self._w_prev, self._w_min, self._w_max)
        self._w_prev = w
        if np.all(np.isfinite(x)):
            self._x_prev = x.copy()
        info = MPCStepInfo(status, "fallback", 0, t_solve, True)
        return w.copy(), info
