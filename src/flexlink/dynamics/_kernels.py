"""Compiled ERLS equations of motion (paper eq. 2), their exact Jacobian, and energies.

Private to :mod:`flexlink.dynamics`: code elsewhere uses :mod:`flexlink.dynamics.compiled`, which
documents the equations and exports the kernels defined here (:func:`rhs`, :func:`jacobian`,
:func:`energies`, :func:`power_terms`) together with the data they take. The helpers below
(kinematics, assembly, forces, a Cholesky factorisation) are for this package only.

``data`` is a :class:`~flexlink.dynamics.compiled.ModelData` built by
:class:`~flexlink.dynamics.ERLSModel`; ``kin`` and ``fem`` name its
:class:`~flexlink.dynamics.compiled.KinematicsData` and
:class:`~flexlink.dynamics.compiled.FemData` fields, whose comments give units and shapes. The
link angles, with derivatives up to third order, come from :mod:`flexlink.mechanisms._kernels`;
the ERLS points' derivatives follow from them term by term as in its ``point_derivatives``.

The right-hand side builds the coupled mass matrix of eq. 2 element by element, without a global
``M``, with its elastic rows in reverse Cuthill–McKee order (``FemData.free_slot``), and factors
it within its envelope (the Cholesky factor of a matrix whose row ``i`` starts at column
``first[i]`` starts there too): at 8 elements per link its rows are then at most 5 columns wide
left of the diagonal instead of 46. Its other arrays come from a workspace
(:func:`rhs_workspace`), and it needs only the link angles' rates ``ω = J q̇`` and convective
accelerations ``η = q̇ᵀ (∂²φ/∂q²) q̇``, not their full second derivatives.

Each function reads the fields it needs before its first call of another kernel: a tuple still
in use after a call is reference-counted array by array, which made ``f(x, τ)`` 4–7 % slower.
For the same reason :func:`rhs_into` hands its helpers arrays rather than the ``FemData`` tuple,
and loops index the element arrays rather than slice them (every view is reference-counted).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from flexlink.mechanisms._kernels import angle_derivatives_cs, angle_rates_into, rates_workspace

__all__ = [
    "energies",
    "jacobian_mass_form",
    "keep_mass",
    "kept_mass",
    "power_terms",
    "rhs",
    "rhs_into",
    "rhs_workspace",
    "solve_mass_form",
]


@njit(cache=True, nogil=True)
def _kinematics(q, kin, order):
    """``(φ, J, H, S, ∂S/∂q, ∂²S/∂q²)``: link angles, ``∂φ/∂q``, ``∂²φ/∂q²`` and ``S = ∂r/∂q``.

    ``S`` and its derivatives have one row per full coordinate; ``H`` above ``order`` is zero and
    the derivatives of ``S`` above ``order`` have no rows.
    """
    phi, _, _, J, H, S, Hr, Tr = _kinematics_cs(q, kin, order)
    return phi, J, H, S, Hr, Tr


@njit(cache=True, nogil=True)
def _kinematics_cs(q, kin, order):
    """:func:`_kinematics` with ``cos φ`` and ``sin φ``: ``(φ, cos φ, sin φ, J, H, S, ∂S, ∂²S)``."""
    # every field is read before the first call, so that ``kin`` is released at once
    n_links, ind, dep = kin.n_links, kin.actuated_links, kin.dependent_links
    loop_c, loop_w = kin.loop_offset, kin.loop_weights
    loop_dep, loop_sign = kin.loop_dyad_links, kin.loop_branch
    kind, point, link = kin.dof_kind, kin.dof_point, kin.dof_link
    pw = kin.point_weights
    phi, cs, sn, J, H, T, _ = angle_derivatives_cs(
        q, n_links, ind, dep, loop_c, loop_w, loop_dep, loop_sign, order
    )
    n = kind.size
    m = ind.size
    m2 = m if order >= 2 else 0
    m3 = m if order >= 3 else 0
    S = np.zeros((n, m))
    Hr = np.zeros((n if order >= 2 else 0, m, m))
    Tr = np.zeros((n if order >= 3 else 0, m, m, m))
    for d in range(n):
        if kind[d] == 2:  # rotation: the link angle's derivatives
            k = link[d]
            for a in range(m):
                S[d, a] = J[k, a]
                for b in range(m2):
                    Hr[d, a, b] = H[k, a, b]
                    for c in range(m3):
                        Tr[d, a, b, c] = T[k, a, b, c]
            continue
        # translation of a point c + Σ_k w_k e(φ_k), term by term as in point_derivatives
        i, x_axis = point[d], kind[d] == 0
        for k in range(n_links):
            w = pw[i, k]
            if w == 0.0:
                continue
            ex, ey = w * cs[k], w * sn[k]
            tk = -ey if x_axis else ex  # component of w e⊥(φ_k)
            ek = ex if x_axis else ey  # component of w e(φ_k)
            for a in range(m):
                S[d, a] += tk * J[k, a]
                for b in range(m2):
                    Hr[d, a, b] += tk * H[k, a, b] - ek * (J[k, a] * J[k, b])
                    for c in range(m3):
                        s = H[k, a, b] * J[k, c] + H[k, a, c] * J[k, b] + H[k, b, c] * J[k, a]
                        t3 = T[k, a, b, c] - J[k, a] * J[k, b] * J[k, c]
                        Tr[d, a, b, c] += tk * t3 - ek * s
    return phi, cs, sn, J, H, S, Hr, Tr


@njit(cache=True, nogil=True)
def _rotate(out, at, a, e, c, s):
    """``out = Tᵀ a[e] T`` with ``T = blkdiag(Rᵀ, 1, Rᵀ, 1)``, ``R = rot(φ)``; ``at`` is workspace.

    ``c, s = cos φ, sin φ``: ``T`` rotates the ``(x, y)`` pair of each node into the link frame.
    ``a`` holds one matrix per element (indexed, not sliced: a view per call costs reference
    counting).
    """
    for i in range(6):  # at = a T
        for p in (0, 3):
            x, y = a[e, i, p], a[e, i, p + 1]
            at[i, p] = x * c - y * s
            at[i, p + 1] = x * s + y * c
            at[i, p + 2] = a[e, i, p + 2]
    for j in range(6):  # out = Tᵀ at
        for p in (0, 3):
            x, y = at[p, j], at[p + 1, j]
            out[p, j] = c * x - s * y
            out[p + 1, j] = s * x + c * y
            out[p + 2, j] = at[p + 2, j]


@njit(cache=True, nogil=True)
def _add_rotated(target, dofs, a, e, c, s, scale):
    """``target[dofs, dofs] += scale · Tᵀ a[e] T`` with ``T`` as in :func:`_rotate`."""
    at = np.empty((6, 6))
    local = np.empty((6, 6))
    _rotate(local, at, a, e, c, s)
    for i in range(6):
        di = dofs[i]
        for j in range(6):
            target[di, dofs[j]] += scale * local[i, j]


@njit(cache=True, nogil=True)
def _add_rotated_times(out, a, e, c, s, scale, v, el_dofs, tmp):
    """``out[i][dofs] += scale · Tᵀ a[e] T v[i][dofs]`` for each row ``i`` of ``v``, ``T`` as in
    :func:`_rotate` (``out``, ``v``: ``(k, n_full)``; ``tmp``: ``(2, 6)`` workspace)."""
    local, w = tmp[0], tmp[1]
    for row in range(v.shape[0]):
        _to_local(local, v[row], el_dofs, e, c, s)
        for i in range(6):
            acc = 0.0
            for j in range(6):
                acc += a[e, i, j] * local[j]
            w[i] = scale * acc
        _add_global(out[row], w, el_dofs, e, c, s)


@njit(cache=True, nogil=True)
def _cholesky_factor(A, first, inv):
    """Overwrite the lower triangle of a symmetric positive definite ``A`` with its Cholesky factor.

    Row ``i`` of ``A`` is zero left of column ``first[i]`` (its envelope), and so is row ``i`` of
    the factor: those entries are neither read nor written. ``inv`` receives ``1 / L[i, i]``
    (products instead of divisions, here and in :func:`_cholesky_substitute`). Returns False,
    with ``A`` part overwritten, when ``A`` is not positive definite.
    """
    n = A.shape[0]
    for i in range(n):
        fi = first[i]
        for j in range(fi, i):
            v = A[i, j]
            for k in range(max(fi, first[j]), j):
                v -= A[i, k] * A[j, k]
            A[i, j] = v * inv[j]
        d = A[i, i]
        for k in range(fi, i):
            d -= A[i, k] * A[i, k]
        if not d > 0.0:
            return False
        A[i, i] = np.sqrt(d)
        inv[i] = 1.0 / A[i, i]
    return True


@njit(cache=True, nogil=True)
def _cholesky_substitute(L, first, inv, x):
    """Overwrite ``x`` (shape (n, k)) with ``A⁻¹ x`` from the factor of :func:`_cholesky_factor`."""
    n = L.shape[0]
    for c in range(x.shape[1]):
        for i in range(n):
            v = x[i, c]
            for k in range(first[i], i):
                v -= L[i, k] * x[k, c]
            x[i, c] = v * inv[i]
        for i in range(n - 1, -1, -1):
            v = x[i, c] * inv[i]
            x[i, c] = v
            for k in range(first[i], i):
                x[k, c] -= L[i, k] * v


@njit(cache=True, nogil=True)
def _solve_coupled(L, first, inv, slot, free, b, tmp):
    """Overwrite ``b`` (shape (n_u + n_q, k), rows in the order of ``x``) with ``Mm⁻¹ b``.

    ``L``, ``first`` and ``inv`` are the factor of :func:`_cholesky_factor` of the coupled mass
    matrix built in the order of ``slot`` (:func:`mass_envelope`); ``tmp`` is workspace of
    ``b``'s shape.
    """
    n_u = free.size
    for i in range(n_u):
        r = slot[free[i]]
        for c in range(b.shape[1]):
            tmp[r, c] = b[i, c]
    for i in range(n_u, b.shape[0]):
        for c in range(b.shape[1]):
            tmp[i, c] = b[i, c]
    _cholesky_substitute(L, first, inv, tmp)
    for i in range(n_u):
        r = slot[free[i]]
        for c in range(b.shape[1]):
            b[i, c] = tmp[r, c]
    for i in range(n_u, b.shape[0]):
        for c in range(b.shape[1]):
            b[i, c] = tmp[i, c]


@njit(cache=True, nogil=True)
def _assemble(phi, omega, fem, n_full):
    """Global ``M``, ``K`` and ``M_G`` at link angles ``φ`` and link angular velocities ``ω``."""
    el_link, el_dofs = fem.element_link, fem.element_dofs
    m_loc, k_loc, x_loc = fem.element_mass, fem.element_stiffness, fem.element_gyroscopic
    hub_diag = fem.lumped_inertia
    M = np.zeros((n_full, n_full))
    K = np.zeros((n_full, n_full))
    MG = np.zeros((n_full, n_full))
    for e in range(el_link.size):
        k = el_link[e]
        c, s = np.cos(phi[k]), np.sin(phi[k])
        dofs = el_dofs[e]
        _add_rotated(M, dofs, m_loc, e, c, s, 1.0)
        _add_rotated(K, dofs, k_loc, e, c, s, 1.0)
        if omega[k] != 0.0:
            _add_rotated(MG, dofs, x_loc, e, c, s, omega[k])
    for d in range(n_full):
        M[d, d] += hub_diag[d]
    return M, K, MG


@njit(cache=True, nogil=True)
def _split(x, n_u, n_q, free, n_full):
    u = x[:n_u]
    q = x[n_u : n_u + n_q].copy()
    ud = x[n_u + n_q : 2 * n_u + n_q]
    qd = x[2 * n_u + n_q :].copy()
    uf, udf = _full_displacements(x, n_u, n_q, free, n_full)
    return u, q, ud, qd, uf, udf


@njit(cache=True, nogil=True)
def _full_displacements(x, n_u, n_q, free, n_full):
    """``(u_f, u̇_f)``: the elastic displacements and velocities of ``x`` in full coordinates."""
    uf = np.empty(n_full)
    udf = np.empty(n_full)
    _full_displacements_into(uf, udf, x, n_u, n_q, free)
    return uf, udf


@njit(cache=True, nogil=True)
def _full_displacements_into(uf, udf, x, n_u, n_q, free):
    """:func:`_full_displacements` into ``uf`` and ``udf``."""
    uf[:] = 0.0
    udf[:] = 0.0
    off = n_u + n_q
    for i in range(n_u):
        uf[free[i]] = x[i]
        udf[free[i]] = x[off + i]


@njit(cache=True, nogil=True)
def _convective(Hr, qd):
    n, m = Hr.shape[0], Hr.shape[1]
    out = np.zeros(n)
    for d in range(n):
        for a in range(m):
            for b in range(m):
                out[d] += Hr[d, a, b] * qd[a] * qd[b]
    return out


@njit(cache=True, nogil=True)
def mass_envelope(element_dofs, free_dofs, n_full, order):
    """Where the coupled mass matrix, built in the order ``order``, can be non-zero.

    ``order`` lists the elastic coordinates in the order the coupled mass matrix is built and
    factored in (the rigid coordinates follow them). Returns ``(slot, first)``: ``slot[i]`` is
    the row of full coordinate ``i`` in that matrix (−1 where it is not free), and elastic row
    ``i`` is zero left of column ``first[i]`` (constant for a mesh).
    """
    n_u = free_dofs.size
    slot = np.full(n_full, -1, dtype=np.int64)
    for k in range(n_u):
        slot[free_dofs[order[k]]] = k
    first = np.arange(n_u)
    for e in range(element_dofs.shape[0]):  # the elements couple their free coordinates
        for i in range(6):
            si = slot[element_dofs[e, i]]
            for j in range(6):
                sj = slot[element_dofs[e, j]]
                if si >= 0 and sj >= 0:
                    first[si] = min(first[si], sj)
    return slot, first


@njit(cache=True, nogil=True)
def _mass_work(fem, m):
    """Arrays to build and solve the coupled mass matrix in: ``(Mm, first, MS, rot, b, inv)``.

    ``Mm`` and ``first`` hold the coupled matrix and its envelope (``first`` set here for the
    elastic rows and by :func:`_coupled_mass_env` for the ``m`` rigid ones), ``MS`` the product
    ``M S``, ``rot`` (n_el + 1, 6, 6) the rotated element matrices and a scratch matrix, ``b``
    (n_u + m, 1) the right-hand side of :func:`_solve_coupled` in the factor's order and
    ``inv`` (n_u + m) the reciprocals of the factor's diagonal.
    """
    n_full = fem.lumped_inertia.size
    n_u = fem.free_dofs.size
    n_c = n_u + m
    first = np.empty(n_c, dtype=np.int64)
    first[:n_u] = fem.coupled_first
    rot = np.empty((fem.element_link.size + 1, 6, 6))
    b, inv = np.empty((n_c, 1)), np.empty(n_c)
    return np.empty((n_c, n_c)), first, np.empty((n_full, m)), rot, b, inv


@njit(cache=True, nogil=True)
def _coupled_mass(cs, sn, S, fem):
    """Lower triangle of the coupled mass matrix ``[[PᵀMP, PᵀMS], [SᵀMP, SᵀMS]]`` of eq. 2.

    Returns ``(Mm, first)`` as :func:`_coupled_mass_env`, in new arrays.
    """
    el = (fem.element_link, fem.element_dofs, fem.element_mass, fem.element_mass_source)
    work = _mass_work(fem, S.shape[1])
    return _coupled_mass_env(cs, sn, S, fem.free_slot, el, fem.lumped_inertia, work)


@njit(cache=True, nogil=True)
def _coupled_mass_env(cs, sn, S, slot, el, hub_diag, work):
    """Lower triangle of the coupled mass matrix, in the arrays of ``work`` (:func:`_mass_work`).

    ``cs, sn`` are ``cos φ, sin φ`` of the link angles, ``slot`` the row of each full
    coordinate (:func:`mass_envelope`), ``el`` the element links, dofs, mass matrices and the
    element each one shares its rotated mass matrix with, ``hub_diag`` the lumped inertias
    (fields of ``FemData``). Each distinct element matrix is rotated once (a uniform mesh has one
    per link) and added where its coordinates couple, without a global ``M``; the entries are
    summed in the order of :func:`_assemble`. Returns ``(Mm, first)``: row ``i`` of ``Mm`` is
    zero left of column ``first[i]`` (see :func:`_cholesky_factor`); entries right of the
    diagonal and left of ``first`` are not set.
    """
    el_link, el_dofs, m_loc, m_src = el
    Mm, first, MS, rot, _, _ = work
    n_full, m = S.shape
    n_u = first.size - m
    n_el = el_link.size
    at = rot[n_el]
    for e in range(n_el):
        if m_src[e] == e:
            k = el_link[e]
            _rotate(rot[e], at, m_loc, e, cs[k], sn[k])
    for si in range(n_u):
        for j in range(first[si], si + 1):
            Mm[si, j] = 0.0
    MS[:, :] = 0.0
    for e in range(n_el):
        g = m_src[e]
        for i in range(6):
            di = el_dofs[e, i]
            si = slot[di]
            for j in range(6):
                dj = el_dofs[e, j]
                mij = rot[g, i, j]
                for a in range(m):
                    MS[di, a] += mij * S[dj, a]
                sj = slot[dj]
                if 0 <= sj <= si:
                    Mm[si, sj] += mij
    for d in range(n_full):
        for a in range(m):
            MS[d, a] += hub_diag[d] * S[d, a]
        if slot[d] >= 0:
            Mm[slot[d], slot[d]] += hub_diag[d]
    for i in range(n_full):
        si = slot[i]
        if si >= 0:
            for a in range(m):
                Mm[n_u + a, si] = MS[i, a]
    _add_sms(Mm, S, MS, n_u)
    for a in range(m):
        r = n_u + a
        f = 0
        while f < r and Mm[r, f] == 0.0:
            f += 1
        first[r] = f
    return Mm, first


@njit(cache=True, nogil=True)
def _mass_matrix(M, S, free):
    """The full coupled mass matrix from a dense global ``M`` (for :meth:`ERLSModel.matrices`)."""
    n_full, m = S.shape
    n_u = free.size
    MS = np.zeros((n_full, m))
    for i in range(n_full):
        for j in range(n_full):
            mij = M[i, j]
            if mij != 0.0:
                for a in range(m):
                    MS[i, a] += mij * S[j, a]
    Mm = np.zeros((n_u + m, n_u + m))
    for i in range(n_u):
        fi = free[i]
        for j in range(n_u):
            Mm[i, j] = M[fi, free[j]]
        for a in range(m):
            Mm[i, n_u + a] = MS[fi, a]
            Mm[n_u + a, i] = MS[fi, a]
    _add_sms(Mm, S, MS, n_u)
    return Mm


@njit(cache=True, nogil=True)
def _add_sms(Mm, S, MS, n_u):
    """Write ``Sᵀ (M S)`` into the trailing ``m × m`` block of the coupled mass matrix ``Mm``."""
    n_full, m = S.shape
    for a in range(m):
        for b in range(m):
            acc = 0.0
            for d in range(n_full):
                acc += S[d, a] * MS[d, b]
            Mm[n_u + a, n_u + b] = acc


@njit(cache=True, nogil=True)
def _forces(M, K, MG, S, Sdq, uf, udf, tau, alpha, beta, fem):
    """Right-hand side of eq. 2 from the assembled matrices (used by the Jacobian)."""
    g_full = fem.gravity
    q_row = (2.0 * MG + alpha * M) @ udf + M @ (Sdq - g_full)
    u_row = beta * (K @ udf) + K @ uf
    return _generalised_forces(q_row, u_row, S, tau, fem)


@njit(cache=True, nogil=True)
def _to_local(vec, src, el_dofs, e, c, s):
    """``vec = T src[dofs]`` for element ``e``: ``(c x + s y, −s x + c y, θ)`` per node."""
    for b0 in (0, 3):
        gx, gy = src[el_dofs[e, b0]], src[el_dofs[e, b0 + 1]]
        vec[b0] = c * gx + s * gy
        vec[b0 + 1] = -s * gx + c * gy
        vec[b0 + 2] = src[el_dofs[e, b0 + 2]]


@njit(cache=True, nogil=True)
def _add_global(dst, loc, el_dofs, e, c, s):
    """``dst[dofs] += Tᵀ loc`` for element ``e``."""
    for b0 in (0, 3):
        lx, ly = loc[b0], loc[b0 + 1]
        dst[el_dofs[e, b0]] += c * lx - s * ly
        dst[el_dofs[e, b0 + 1]] += s * lx + c * ly
        dst[el_dofs[e, b0 + 2]] += loc[b0 + 2]


@njit(cache=True, nogil=True)
def _element_forces_into(rows, vec, cs, sn, omega, uf, udf, acc_g, damping, el, mkx, hub_diag):
    """``rows = ((2M_G + αM) u̇_f + M a, βK u̇_f + K u_f)``, element by element in local frames.

    Equal to the products with the assembled matrices of :func:`_assemble` (which the Jacobian
    uses), at the cost of rotating vectors instead of matrices. ``rows`` (2, n_full) and ``vec``
    (5, 6) are overwritten; ``damping`` is ``(α, β)``, ``el`` the element links and dofs,
    ``mkx`` the element mass, stiffness and gyroscopic matrices (fields of ``FemData``).
    """
    alpha, beta = damping
    el_link, el_dofs = el
    m_loc, k_loc, x_loc = mkx
    n_full = hub_diag.size
    q_row, u_row = rows[0], rows[1]
    va, vb, vg, lq, lu = vec[0], vec[1], vec[2], vec[3], vec[4]
    rows[:, :] = 0.0
    for e in range(el_link.size):
        k = el_link[e]
        c, s = cs[k], sn[k]
        _to_local(va, udf, el_dofs, e, c, s)
        _to_local(vb, uf, el_dofs, e, c, s)
        _to_local(vg, acc_g, el_dofs, e, c, s)
        two_w = 2.0 * omega[k]
        for i in range(6):
            aq = 0.0
            au = 0.0
            for j in range(6):
                mij = m_loc[e, i, j]
                aq += (two_w * x_loc[e, i, j] + alpha * mij) * va[j] + mij * vg[j]
                au += k_loc[e, i, j] * (beta * va[j] + vb[j])
            lq[i] = aq
            lu[i] = au
        _add_global(q_row, lq, el_dofs, e, c, s)
        _add_global(u_row, lu, el_dofs, e, c, s)
    for d in range(n_full):
        q_row[d] += hub_diag[d] * (alpha * udf[d] + acc_g[d])


@njit(cache=True, nogil=True)
def _generalised_forces(q_row, u_row, S, tau, fem):
    """Right-hand side ``[−Pᵀ(q_row + u_row), Sᵀ(B_f τ − q_row)]`` of eq. 2 from nodal forces."""
    return _generalised(q_row, u_row, S, tau, fem.free_dofs, fem.torque_map)


@njit(cache=True, nogil=True)
def _generalised(q_row, u_row, S, tau, free, b_full):
    """:func:`_generalised_forces` from the free coordinates and ``B_f``."""
    h = np.empty(free.size + S.shape[1])
    _generalised_into(h, q_row, u_row, S, tau, free, b_full)
    return h


@njit(cache=True, nogil=True)
def _generalised_into(h, q_row, u_row, S, tau, free, b_full):
    """:func:`_generalised` into ``h``."""
    n_full, m = S.shape
    n_u = free.size
    for i in range(n_u):
        h[i] = -(q_row[free[i]] + u_row[free[i]])
    for a in range(m):
        acc = 0.0
        for d in range(n_full):
            f_d = 0.0
            for c in range(m):
                f_d += b_full[d, c] * tau[c]
            acc += S[d, a] * (f_d - q_row[d])
        h[n_u + a] = acc


@njit(cache=True, nogil=True)
def rhs(x, tau, data):
    """State derivative ``ẋ = f(x, τ)`` of the ERLS model.

    Parameters
    ----------
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    tau
        Actuator torques (N m), shape ``(n_q,)``, float64.
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.

    Returns
    -------
    numpy.ndarray
        ``ẋ``, shape of ``x``; NaN where the coupled mass matrix is not positive definite.
    """
    out = np.empty(x.size)
    rhs_into(out, x, tau, data, rhs_workspace(data))
    return out


@njit(cache=True, nogil=True)
def rhs_workspace(data):
    """Workspace for :func:`rhs_into`: the arrays the coupled mass matrix is built in.

    Parameters
    ----------
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.

    Returns
    -------
    tuple
        Arrays that :func:`rhs_into` overwrites; one workspace per thread.
    """
    kin, fem = data.kinematics, data.fem
    n_q = data.n_q
    n_full = fem.lumped_inertia.size
    vectors = (
        np.empty((2, n_full)),  # u_f, u̇_f
        np.empty((2, n_full)),  # the nodal force rows of _element_forces_into
        np.empty((n_full, n_q)),  # S
        np.empty(n_full),  # convective acceleration minus gravity
        np.empty((5, 6)),  # element vectors
        np.empty((data.n_u + n_q, 1)),  # generalised forces, then accelerations
    )
    rates = rates_workspace(kin.n_links, n_q, kin.loop_offset.shape[0])
    n_c = data.n_u + n_q
    kept = (np.empty((n_c, n_c)), np.zeros(1, dtype=np.int64))  # see keep_mass
    return _mass_work(fem, n_q), rates, vectors, kept


@njit(cache=True, nogil=True)
def keep_mass(work):
    """Make the next :func:`rhs_into` with ``work`` keep a copy of the coupled mass matrix.

    The copy, for :func:`kept_mass`, costs a fraction of building the matrix again: one
    ``rhs_into`` builds it anyway, and factors it in place.
    """
    work[3][1][0] = 1


@njit(cache=True, nogil=True)
def kept_mass(work):
    """The coupled mass matrix kept by :func:`rhs_into` after :func:`keep_mass`.

    Laid out as the ``mass`` of :func:`jacobian_mass_form` (the lower triangle of each elastic
    row from its envelope's first column, the rigid rows in full; the rest is not set), at the
    state of the ``rhs_into`` call that kept it.
    """
    return work[3][0]


@njit(cache=True, nogil=True)
def rhs_into(out, x, tau, data, work):
    """:func:`rhs` written into ``out``, with the arrays of ``work`` (:func:`rhs_workspace`).

    Parameters
    ----------
    out
        ``ẋ`` on return, shape of ``x``, float64; NaN where the coupled mass matrix is not
        positive definite.
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    tau
        Actuator torques (N m), shape ``(n_q,)``, float64.
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.
    work
        A workspace of :func:`rhs_workspace` for the same model; after :func:`keep_mass` it
        also receives a copy of the coupled mass matrix at ``x``.
    """
    kin, fem = data.kinematics, data.fem
    n_u, n_q = data.n_u, data.n_q
    damping = (data.rayleigh_alpha, data.rayleigh_beta)
    free, b_full = fem.free_dofs, fem.torque_map
    g_full, hub = fem.gravity, fem.lumped_inertia
    loops = (kin.loop_offset, kin.loop_weights, kin.loop_dyad_links, kin.loop_branch)
    links = (kin.actuated_links, kin.dependent_links)
    dof_maps = (kin.dof_kind, kin.dof_point, kin.dof_link, kin.point_weights)
    mkx = (fem.element_mass, fem.element_stiffness, fem.element_gyroscopic)
    slot = fem.free_slot
    el = (fem.element_link, fem.element_dofs, fem.element_mass, fem.element_mass_source)
    mass_work, rates, vectors, kept = work
    ufd, rows, S, acc_g, vec, h2 = vectors
    uf, udf = ufd[0], ufd[1]
    nr = n_u + n_q
    _full_displacements_into(uf, udf, x, n_u, n_q, free)
    q, qd = x[n_u:nr], x[nr + n_u :]
    regular = _erls_rates_into(S, acc_g, q, qd, links, loops, dof_maps, rates)
    cs, sn, omega = rates[1], rates[2], rates[4]
    for d in range(g_full.size):
        acc_g[d] -= g_full[d]
    _element_forces_into(rows, vec, cs, sn, omega, uf, udf, acc_g, damping, el[:2], mkx, hub)
    h = h2[:, 0]
    _generalised_into(h, rows[0], rows[1], S, tau, free, b_full)
    Mm, first = _coupled_mass_env(cs, sn, S, slot, el, hub, mass_work)
    if kept[1][0]:
        kept[1][0] = 0
        copy = kept[0]
        for i in range(nr):
            for j in range(first[i] if i < n_u else 0, i + 1):
                copy[i, j] = Mm[i, j]
    out[:nr] = x[nr:]
    inv = mass_work[5]
    if regular and _cholesky_factor(Mm, first, inv):
        _solve_coupled(Mm, first, inv, slot, free, h2, mass_work[4])
        out[nr:] = h
    else:
        out[nr:] = np.nan


@njit(cache=True, nogil=True)
def _erls_rates_into(S, acc, q, qd, links, loops, dof_maps, rates):
    """``S = ∂r/∂q`` and the convective acceleration ``Ṡq̇`` of the ERLS coordinates, in place.

    ``links`` is ``(actuated, dependent)`` links, ``loops`` the loop closures' offsets,
    weights, dyad links and branches, ``dof_maps`` the kind, point and link of each full
    coordinate and the points' weights (fields of ``KinematicsData``); ``rates`` is the
    workspace of :func:`~flexlink.mechanisms._kernels.angle_rates_into`, filled on return.
    A point ``c + Σ_k w_k e(φ_k)`` moves with ``Σ_k w_k e⊥(φ_k) ω_k`` and has the convective
    acceleration ``Σ_k w_k (e⊥(φ_k) η_k − e(φ_k) ω_k²)``. Returns False where the loop closure is
    singular.
    """
    ind, dep = links
    loop_c, loop_w, loop_dep, loop_sign = loops
    kind, point, link, pw = dof_maps
    regular = angle_rates_into(q, qd, ind, dep, loop_c, loop_w, loop_dep, loop_sign, rates)
    cs, sn, J, omega, eta = rates[1], rates[2], rates[3], rates[4], rates[5]
    n, m = S.shape
    for d in range(n):
        if kind[d] == 2:  # rotation: the link angle's
            k = link[d]
            for a in range(m):
                S[d, a] = J[k, a]
            acc[d] = eta[k]
            continue
        i, x_axis = point[d], kind[d] == 0
        for a in range(m):
            S[d, a] = 0.0
        ad = 0.0
        for k in range(cs.size):
            w = pw[i, k]
            if w == 0.0:
                continue
            ex, ey = w * cs[k], w * sn[k]
            tk = -ey if x_axis else ex  # component of w e⊥(φ_k)
            ek = ex if x_axis else ey  # component of w e(φ_k)
            for a in range(m):
                S[d, a] += tk * J[k, a]
            ad += tk * eta[k] - ek * omega[k] * omega[k]
        acc[d] = ad
    return regular


@njit(cache=True, nogil=True)
def solve_mass_form(mass, r1, r2, r_tau, first, position):
    """``(A, B)`` from the outputs of :func:`jacobian_mass_form`: its solve, in the order of ``x``.

    A kernel of its own, which does not call :func:`jacobian_mass_form`: compiling a caller
    optimises its callees' code again, and the Jacobian's body is the costliest to optimise.
    Rows below the first ``n_r`` are NaN where ``Mm`` is not positive definite.
    """
    nr = position.size
    n_q = r_tau.shape[1]
    nx = 2 * nr
    sol = np.empty((nr, nx + n_q))
    sol[:, :nr] = r1
    sol[:, nr:nx] = r2
    sol[:, nx:] = r_tau
    L = mass.copy()
    inv = np.empty(nr)
    if _cholesky_factor(L, first, inv):
        _cholesky_substitute(L, first, inv, sol)
    else:
        sol[:, :] = np.nan
    A = np.zeros((nx, nx))
    B = np.zeros((nx, n_q))
    for i in range(nr):
        A[i, nr + i] = 1.0
        pi = position[i]
        for j in range(nr):
            A[nr + i, j] = sol[pi, position[j]]
            A[nr + i, nr + j] = sol[pi, nr + position[j]]
        for a in range(n_q):
            B[nr + i, a] = sol[pi, nx + a]
    return A, B


@njit(cache=True, nogil=True)
def jacobian_mass_form(x, tau, data):
    """The lower blocks of the exact Jacobian of :func:`rhs` as ``Mm⁻¹ [R1, R2]``, unsolved.

    ``Mm`` is the coupled mass matrix of eq. 2 and ``R1``, ``R2`` are the derivatives of its
    right-hand side minus ``(∂Mm/∂q) q̈`` with respect to ``[u, q]`` and ``[u̇, q̇]``; all three
    are zero outside one envelope, narrow for every mesh, which makes the iteration matrix of an
    implicit integrator cheap to factor. ``flexlink.dynamics.compiled.jacobian`` solves them.

    Parameters
    ----------
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    tau
        Actuator torques (N m), shape ``(n_q,)``, float64.
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.

    Returns
    -------
    mass : numpy.ndarray
        ``Mm``, shape ``(n_r, n_r)`` with ``n_r = n_u + n_q``: its lower triangle from column
        ``first[i]`` of each row ``i`` (the rest is not set).
    r1, r2 : numpy.ndarray
        ``R1`` and ``R2``, shape ``(n_r, n_r)``, zero outside the same envelope (row ``i`` and
        column ``i`` from ``first[i]`` to the diagonal).
    r_tau : numpy.ndarray
        The derivatives with respect to ``τ``, so that ``∂f/∂τ`` has the lower block
        ``Mm⁻¹ r_tau``, shape ``(n_r, n_q)``.
    first : numpy.ndarray
        The envelope, int64, shape ``(n_r,)``.
    position : numpy.ndarray
        Row of each coordinate of ``[u, q]`` in these matrices, int64, shape ``(n_r,)``.
    """
    kin, fem = data.kinematics, data.fem
    n_u, n_q = data.n_u, data.n_q
    alpha, beta = data.rayleigh_alpha, data.rayleigh_beta
    free, el_link, el_dofs = fem.free_dofs, fem.element_link, fem.element_dofs
    slot = fem.free_slot
    x_loc = fem.element_gyroscopic
    dm_loc, dk_loc = fem.element_mass_dphi, fem.element_stiffness_dphi
    dx_loc = fem.element_gyroscopic_dphi
    b_full, g_full = fem.torque_map, fem.gravity
    n_full = kin.dof_kind.size
    u, q, ud, qd, uf, udf = _split(x, n_u, n_q, free, n_full)
    # a typed order: one compilation, shared with energies, power_terms and Python callers
    phi, J, H, S, Hr, Tr = _kinematics(q, kin, np.int64(3))
    omega = J @ qd
    M, K, MG = _assemble(phi, omega, fem, n_full)
    Sdq = _convective(Hr, qd)
    cs, sn = np.cos(phi), np.sin(phi)
    Mm, first = _coupled_mass(cs, sn, S, fem)
    h = _forces(M, K, MG, S, Sdq, uf, udf, tau, alpha, beta, fem)
    inv = np.empty(first.size)
    mass = Mm.copy()
    definite = _cholesky_factor(Mm, first, inv)  # factored once for both solves
    acc = h.copy() if definite else np.full(h.size, np.nan)
    if definite:
        acc2 = acc.reshape(acc.size, 1)
        _solve_coupled(Mm, first, inv, slot, free, acc2, np.empty_like(acc2))
    accf_u = np.zeros(n_full)
    accf_u[free] = acc[:n_u]
    acc_q = acc[n_u:]
    nr = n_u + n_q
    nx = x.size
    rhs_cols = np.zeros((nr, nx + n_q))
    # ∂h/∂u and ∂h/∂u̇
    D = 2.0 * MG + alpha * M
    for j in range(n_u):
        fj = free[j]
        for i in range(n_u):
            rhs_cols[i, j] = -K[free[i], fj]
            rhs_cols[i, nr + j] = -(D[free[i], fj] + beta * K[free[i], fj])
        for a in range(n_q):
            acc_s = 0.0
            for d in range(n_full):
                acc_s += S[d, a] * D[d, fj]
            rhs_cols[n_u + a, nr + j] = -acc_s
    # ∂h/∂q̇ and ∂h/∂q: the derivatives of M, K and M_G in q_c only ever multiply vectors, so
    # they are applied element by element, never assembled
    base = D @ udf + M @ (Sdq - g_full)  # Coriolis-like and inertial terms of the q row
    MS = M @ S
    tau_f = b_full @ tau
    # the vectors that ∂M/∂q_c multiplies, one per row: Sdq − g, u̇, the acceleration's u part,
    # S's columns
    by_dm = np.empty((3 + n_q, n_full))
    by_dm[0] = Sdq - g_full
    by_dm[1] = udf
    by_dm[2] = accf_u
    by_dm[3:] = S.T
    by_dk = np.empty((2, n_full))  # those ∂K/∂q_c multiplies: u̇ and u
    by_dk[0] = udf
    by_dk[1] = uf
    by_mg = by_dk[:1].copy()  # that M_G and its derivative multiply: u̇
    tmp = np.empty((2, 6))
    for c in range(n_q):
        dm_v = np.zeros((3 + n_q, n_full))  # (∂M/∂q_c) by_dm, row by row
        dk_v = np.zeros((2, n_full))  # (∂K/∂q_c) by_dk
        mg1_v = np.zeros((1, n_full))  # (∂M_G/∂q̇_c) u̇
        dmg_v = np.zeros((1, n_full))  # (∂M_G/∂q_c) u̇
        for e in range(el_link.size):
            k = el_link[e]
            jc = J[k, c]
            domega = 0.0
            for a in range(n_q):
                domega += H[k, a, c] * qd[a]
            ck, sk = cs[k], sn[k]
            if jc != 0.0:
                _add_rotated_times(mg1_v, x_loc, e, ck, sk, jc, by_mg, el_dofs, tmp)
                _add_rotated_times(dm_v, dm_loc, e, ck, sk, jc, by_dm, el_dofs, tmp)
                _add_rotated_times(dk_v, dk_loc, e, ck, sk, jc, by_dk, el_dofs, tmp)
                _add_rotated_times(dmg_v, dx_loc, e, ck, sk, omega[k] * jc, by_mg, el_dofs, tmp)
            if domega != 0.0:
                _add_rotated_times(dmg_v, x_loc, e, ck, sk, domega, by_mg, el_dofs, tmp)
        # q̇ column
        dsdq_qd = np.zeros(n_full)
        for d in range(n_full):
            for b in range(n_q):
                dsdq_qd[d] += 2.0 * Hr[d, c, b] * qd[b]
        v = -2.0 * mg1_v[0] - M @ dsdq_qd
        col = nr + n_u + c
        rhs_cols[:n_u, col] = v[free]
        rhs_cols[n_u:, col] = S.T @ v
        # q column
        dS = Hr[:, :, c].copy()
        dSdq = np.zeros(n_full)
        for d in range(n_full):
            for a in range(n_q):
                for b in range(n_q):
                    dSdq[d] += Tr[d, a, b, c] * qd[a] * qd[b]
        dcor = 2.0 * dmg_v[0] + alpha * dm_v[1]
        dinertial = dm_v[0] + M @ dSdq
        dhu = -(dcor + beta * dk_v[0] + dinertial + dk_v[1])
        dhq = -dS.T @ base - S.T @ (dcor + dinertial) + dS.T @ tau_f
        # − (∂Mm/∂q_c) acc
        dMS = dm_v[3:].T + M @ dS
        corr_u = dm_v[2] + dMS @ acc_q
        corr_q = dMS.T @ accf_u + (dS.T @ MS + S.T @ dMS) @ acc_q
        rhs_cols[:n_u, n_u + c] = dhu[free] - corr_u[free]
        rhs_cols[n_u:, n_u + c] = dhq - corr_q
    # ∂h/∂τ
    rhs_cols[n_u:, nx:] = S.T @ b_full
    # in the mass solve's order, the envelope extended to R's rigid columns (they reach every
    # row; the mass matrix's rigid rows are set in full)
    first = first.copy()
    first[n_u:] = 0
    position = np.arange(nr)
    for i in range(n_u):
        position[i] = slot[free[i]]
    r1 = np.empty((nr, nr))
    r2 = np.empty((nr, nr))
    r_tau = np.empty((nr, n_q))
    for i in range(nr):
        pi = position[i]
        for j in range(nr):
            r1[pi, position[j]] = rhs_cols[i, j]
            r2[pi, position[j]] = rhs_cols[i, nr + j]
        for a in range(n_q):
            r_tau[pi, a] = rhs_cols[i, nx + a]
    return mass, r1, r2, r_tau, first, position


@njit(cache=True, nogil=True)
def energies(x, data):
    """``(kinetic, elastic)`` energy (J): ERLS plus elastic motion, and strain energy.

    Parameters
    ----------
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.

    Returns
    -------
    kinetic : float
        ``½ vᵀ M v`` with the nodal velocities ``v = u̇_f + S q̇`` (J).
    elastic : float
        ``½ u_fᵀ K u_f`` (J).
    """
    kin, fem = data.kinematics, data.fem
    n_u, n_q = data.n_u, data.n_q
    n_full = kin.dof_kind.size
    u, q, ud, qd, uf, udf = _split(x, n_u, n_q, fem.free_dofs, n_full)
    phi, J, H, S, Hr, Tr = _kinematics(q, kin, np.int64(1))
    M, K, MG = _assemble(phi, np.zeros(phi.size), fem, n_full)
    v = udf + S @ qd
    return 0.5 * v @ (M @ v), 0.5 * uf @ (K @ uf)


@njit(cache=True, nogil=True)
def power_terms(x, tau, data):
    """``(input power, dissipated power)`` (W): torques and gravity in, Rayleigh damping out.

    Parameters
    ----------
    x
        State ``[u, q, u̇, q̇]``, shape ``(2 (n_u + n_q),)``, float64.
    tau
        Actuator torques (N m), shape ``(n_q,)``, float64.
    data
        The model's :class:`~flexlink.dynamics.compiled.ModelData`.

    Returns
    -------
    p_in : float
        Power of the torques and of gravity (W).
    p_d : float
        Power dissipated by Rayleigh damping, ``α u̇_fᵀ M v + β u̇_fᵀ K u̇_f`` (W).
    """
    kin, fem = data.kinematics, data.fem
    n_u, n_q = data.n_u, data.n_q
    alpha, beta = data.rayleigh_alpha, data.rayleigh_beta
    b_full, g_full = fem.torque_map, fem.gravity
    n_full = kin.dof_kind.size
    u, q, ud, qd, uf, udf = _split(x, n_u, n_q, fem.free_dofs, n_full)
    phi, J, H, S, Hr, Tr = _kinematics(q, kin, np.int64(1))
    M, K, MG = _assemble(phi, np.zeros(phi.size), fem, n_full)
    v = udf + S @ qd
    p_in = (b_full @ tau) @ (S @ qd) + (M @ g_full) @ v
    p_d = alpha * (udf @ (M @ v)) + beta * (udf @ (K @ udf))
    return p_in, p_d
