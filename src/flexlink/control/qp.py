"""Dense convex QP solvers (daqp, quadprog) behind one small interface.

The problem solved is

.. math::

    \\min_x \\tfrac12 x^T H x + f^T x \\quad \\text{s.t.}\\quad
    l \\le x \\le u,\\; b_l \\le A x \\le b_u,

with ``H`` symmetric positive definite. Infinite bounds mean "no bound". The matrices ``H`` and
``A`` are set once (:meth:`DenseQP.set_matrices`) and only the vectors change per solve, the
pattern of a condensed MPC whose prediction model is fixed between relinearisations.

``daqp`` keeps one workspace (:class:`daqp.Model`) across solves, so its active set warm-starts the
next solve. ``quadprog`` receives the inverse Cholesky factor of ``H`` computed once per matrix
update (``factorized=True``), so each of its solves skips the factorisation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import daqp
import numpy as np
import quadprog
import scipy.linalg

from flexlink.errors import ConfigurationError, ParameterError

__all__ = ["QP_SOLVERS", "DenseQP", "QPMatrices", "QPResult", "factor_qp"]

QP_SOLVERS: tuple[str, ...] = ("daqp", "quadprog")
"""Names of the supported QP solvers."""

SolverName = Literal["daqp", "quadprog"]


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one QP solve.

    Attributes
    ----------
    x : numpy.ndarray or None
        The minimiser, or ``None`` when the solver failed.
    success : bool
        True when the solver reports an optimal solution.
    status : str
        ``"optimal"``, ``"infeasible"``, ``"iteration_limit"`` or ``"error: ..."``.
    exitflag : int
        The solver's raw exit code (daqp's ``exitflag``; 1 / -1 for quadprog).
    iterations : int
        Active-set iterations reported by the solver.
    solve_time_s : float
        Wall-clock time of the solver call, in seconds.
    solver : str
        Name of the solver that produced this result.
    solver_time_s : float
        Time the solver itself reports for the solve (daqp's own timer), without the call
        overhead; NaN when the solver reports none (quadprog).
    """

    x: np.ndarray | None
    success: bool
    status: str
    exitflag: int
    iterations: int
    solve_time_s: float
    solver: str
    solver_time_s: float = float("nan")


_DAQP_STATUS = {
    1: "optimal",
    2: "optimal",  # soft-constraint optimum
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "initial_working_set_overdetermined",
}


class QPMatrices:
    """The fixed part of a :class:`DenseQP`, factorised once (see :func:`factor_qp`).

    Attributes
    ----------
    H, A : numpy.ndarray
        Hessian (symmetrised) and general constraint matrix.
    rinv : numpy.ndarray
        quadprog's factorised form ``R⁻¹`` with ``H = Rᵀ R``.
    Cqp : numpy.ndarray
        quadprog's constraint matrix ``[I, −I, Aᵀ, −Aᵀ]``.
    """

    __slots__ = ("A", "Cqp", "H", "_daqp", "rinv")

    def __init__(self, H: np.ndarray, A: np.ndarray, rinv: np.ndarray, Cqp: np.ndarray,
                 daqp_model: daqp.Model | None) -> None:  # fmt: skip
        self.H, self.A, self.rinv, self.Cqp = H, A, rinv, Cqp
        self._daqp = daqp_model

    def take_daqp(self) -> daqp.Model | None:
        """The daqp workspace set up with these matrices, once (``None`` afterwards).

        A workspace keeps its active set between solves, so it must serve one QP only.
        """
        model, self._daqp = self._daqp, None
        return model


def factor_qp(
    H: np.ndarray,
    A: np.ndarray,
    cholesky: np.ndarray | None = None,
    solver: str = "daqp",
    max_iterations: int = 1000,
) -> QPMatrices:
    """Factorise the fixed part of a dense QP, without touching any solver in use (thread-safe).

    Parameters
    ----------
    H : numpy.ndarray
        Hessian (n × n), symmetric positive definite.
    A : numpy.ndarray
        General constraint matrix (m × n), m may be 0.
    cholesky : numpy.ndarray, optional
        The lower Cholesky factor of ``H``, when the caller already has it.
    solver : {"daqp", "quadprog"}
        With daqp, a workspace is also set up (with placeholder vectors: each solve sets them),
        so that putting the matrices in force costs no factorisation.
    max_iterations : int
        daqp's iteration limit per solve.

    Raises
    ------
    ParameterError
        If the shapes are wrong or ``H`` is not symmetric positive definite.
    """
    H = np.array(H, dtype=float)
    n = H.shape[0]
    if H.shape != (n, n):
        raise ParameterError(f"H must be square, got shape {H.shape}")
    H = 0.5 * (H + H.T)
    try:
        L = np.linalg.cholesky(H) if cholesky is None else np.asarray(cholesky, dtype=float)
    except np.linalg.LinAlgError:
        raise ParameterError(
            "H must be symmetric positive definite (increase the input-increment weight)"
        ) from None
    A = np.array(A, dtype=float)
    if A.ndim != 2 or A.shape[1] != n:
        raise ParameterError(f"A must have shape (m, {n}), got {A.shape}")
    # quadprog's factorized form wants R^{-1} with H = R^T R, R upper triangular (R = L^T).
    rinv = scipy.linalg.solve_triangular(L.T, np.eye(n), lower=False)
    Cqp = np.hstack([np.eye(n), -np.eye(n), A.T, -A.T])
    model = None
    if solver == "daqp":
        m = A.shape[0]
        model = daqp.Model()
        model.settings = {"iter_limit": int(max_iterations)}
        ones = np.ones(n + m)
        flag, _ = model.setup(H, np.zeros(n), A, ones, -ones, np.zeros(n + m, dtype=np.int32))
        if flag < 0:
            model = None  # set up again, and reported, at the first solve
    return QPMatrices(H, A, rinv, Cqp, model)


class DenseQP:
    """A dense QP with fixed matrices and per-solve vectors, solved by daqp or quadprog.

    Parameters
    ----------
    n : int
        Number of decision variables.
    m : int
        Number of rows of the general constraint matrix ``A`` (may be 0).
    solver : {"daqp", "quadprog"}
        The solver to use.
    max_iterations : int
        daqp's iteration limit per solve.

    Notes
    -----
    Call :meth:`set_matrices` before the first :meth:`solve`. A solver exception is caught and
    reported as an unsuccessful :class:`QPResult`; :meth:`solve` never raises.
    """

    def __init__(
        self, n: int, m: int, solver: SolverName = "daqp", max_iterations: int = 1000
    ) -> None:
        if solver not in QP_SOLVERS:
            raise ConfigurationError(f"solver must be one of {list(QP_SOLVERS)}, got {solver!r}")
        self.n = int(n)
        self.m = int(m)
        self.solver: str = solver
        self.max_iterations = int(max_iterations)
        self._H: np.ndarray | None = None
        self._A = np.zeros((self.m, self.n))
        self._rinv: np.ndarray | None = None
        self._daqp: daqp.Model | None = None
        self._daqp_ready = False
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        self._bu = np.empty(self.n + self.m)
        self._bl = np.empty(self.n + self.m)
        self._Cqp: np.ndarray | None = None

    # ------------------------------------------------------------------ matrices
    def set_matrices(
        self, H: np.ndarray, A: np.ndarray | None = None, cholesky: np.ndarray | None = None
    ) -> None:
        """Set the Hessian ``H`` (n × n, SPD) and the general constraint matrix ``A`` (m × n).

        ``cholesky``, the lower Cholesky factor of ``H`` when the caller already has it, saves
        factorising ``H`` again. Equivalent to ``use(factor_qp(...))``.

        Raises
        ------
        ParameterError
            If the shapes are wrong or ``H`` is not symmetric positive definite.
        """
        if A is None:
            A = self._A
        self.use(factor_qp(H, A, cholesky, self.solver, self.max_iterations))

    def use(self, matrices: QPMatrices) -> None:
        """Put matrices built by :func:`factor_qp` in force (cheap: no factorisation).

        Raises
        ------
        ParameterError
            If their shapes do not match ``(n, m)``.
        """
        if matrices.H.shape != (self.n, self.n) or matrices.A.shape != (self.m, self.n):
            raise ParameterError(
                f"QP matrices of shapes H {matrices.H.shape}, A {matrices.A.shape} do not fit "
                f"n = {self.n}, m = {self.m}"
            )
        self._H, self._A = matrices.H, matrices.A
        self._rinv, self._Cqp = matrices.rinv, matrices.Cqp
        self._daqp = matrices.take_daqp() if self.solver == "daqp" else None
        self._daqp_ready = self._daqp is not None

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        f: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        bl: np.ndarray,
        bu: np.ndarray,
        solver: str | None = None,
    ) -> QPResult:
        """Solve the QP for the given vectors.

        Parameters
        ----------
        f : numpy.ndarray
            Linear cost term, shape (n,).
        lb, ub : numpy.ndarray
            Simple bounds on ``x``, shape (n,); ``±inf`` for none.
        bl, bu : numpy.ndarray
            Bounds on ``A x``, shape (m,); ``±inf`` for none.
        solver : str, optional
            Override the solver for this call (e.g. a quadprog retry after a daqp failure).

        Returns
        -------
        QPResult
            Never raises: a solver error is reported with ``success=False``.
        """
        if self._H is None:
            raise ConfigurationError("DenseQP.set_matrices must be called before solve")
        n = self.n
        try:
            self._bu[:n] = ub
            self._bu[n:] = bu
            self._bl[:n] = lb
            self._bl[n:] = bl
        except ValueError as exc:
            name = str(self.solver if solver is None else solver)
            return QPResult(None, False, f"error: {exc}", -99, 0, 0.0, name)
        return self.solve_stacked(f, self._bl, self._bu, solver)

    def solve_stacked(
        self, f: np.ndarray, lower: np.ndarray, upper: np.ndarray, solver: str | None = None
    ) -> QPResult:
        """Solve with the bounds stacked as ``[x; A x]``: the lower-overhead form of :meth:`solve`.

        Parameters
        ----------
        f : numpy.ndarray
            Linear cost term, shape (n,), float64.
        lower, upper : numpy.ndarray
            ``[l; b_l]`` and ``[u; b_u]``, shape (n + m,), float64 and contiguous (daqp reads
            them in place); ``±inf`` for none.
        solver : str, optional
            Override the solver for this call.

        Returns
        -------
        QPResult
            Never raises: a solver error is reported with ``success=False``.
        """
        if self._H is None:
            raise ConfigurationError("DenseQP.set_matrices must be called before solve")
        name = self.solver if solver is None else solver
        t0 = time.perf_counter()
        try:
            if name == "daqp":
                return self._solve_daqp(f, lower, upper, t0)
            return self._solve_quadprog(f, lower, upper, t0)
        except Exception as exc:  # a solver failure must not stop a run
            return QPResult(
                None, False, f"error: {exc}", -99, 0, time.perf_counter() - t0, str(name)
            )

    def _solve_daqp(self, f, lower, upper, t0: float) -> QPResult:
        if self._daqp is None or not self._daqp_ready:
            self._daqp = daqp.Model()
            self._daqp.settings = {"iter_limit": self.max_iterations}
            self._sense[:] = 0
            flag, _ = self._daqp.setup(self._H, f, self._A, upper, lower, self._sense)
            if flag < 0:
                self._daqp = None
                return QPResult(
                    None, False, f"error: setup {flag}", int(flag), 0,
                    time.perf_counter() - t0, "daqp",
                )  # fmt: skip
            self._daqp_ready = True
        else:
            self._daqp.update(f=f, bupper=upper, blower=lower)
        x, _, flag, info = self._daqp.solve()
        dt = time.perf_counter() - t0
        ok = flag > 0
        if not ok:
            # do not warm-start the next solve from a failed working set
            self._daqp_ready = False
        status = _DAQP_STATUS.get(int(flag), f"exitflag {int(flag)}")
        return QPResult(
            np.array(x) if ok else None, ok, status, int(flag), int(info["iterations"]), dt,
            "daqp", float(info["solve_time"]),
        )  # fmt: skip

    def _solve_quadprog(self, f, lower, upper, t0: float) -> QPResult:
        n = self.n
        b = np.concatenate([lower[:n], -upper[:n], lower[n:], -upper[n:]])
        keep = np.isfinite(b)
        C = self._Cqp[:, keep]
        try:
            sol = quadprog.solve_qp(self._rinv, -np.asarray(f), C, b[keep], 0, factorized=True)
        except ValueError as exc:
            msg = str(exc)
            status = "infeasible" if "constraints are inconsistent" in msg else f"error: {msg}"
            return QPResult(None, False, status, -1, 0, time.perf_counter() - t0, "quadprog")
        dt = time.perf_counter() - t0
        return QPResult(sol[0], True, "optimal", 1, int(sol[3][0]), dt, "quadprog")
