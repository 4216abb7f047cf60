"""The ERLS finite-element model of a planar flexible-link mechanism (paper eq. 2)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

from flexlink.dynamics import _kernels, compiled
from flexlink.dynamics.compiled import FemData, KinematicsData, ModelData
from flexlink.dynamics.dofs import DofMap, build_dof_map
from flexlink.errors import ParameterError
from flexlink.fem import (
    OMEGA6,
    element_gyroscopic,
    element_mass,
    element_stiffness,
    shape_functions,
)
from flexlink.mechanisms import Linkage, Mechanism
from flexlink.validation import finite_array, non_negative

__all__ = ["ERLSModel", "Observable"]


@dataclass(frozen=True)
class Observable:
    """A named linear functional of the elastic displacements, ``y = c(φ) · u``.

    ``kind`` is ``"transverse"`` or ``"axial"`` (local deflection of ``link`` at distance ``s``
    from its start, from the element's shape functions), or ``"x"`` / ``"y"`` (a global component
    of the elastic displacement of joint ``joint``).
    """

    name: str
    kind: str
    link: int = -1
    s: float = 0.0
    joint: str = ""


class ERLSModel:
    """Nonlinear ERLS dynamics of a mechanism with state ``x = [u, q, u̇, q̇]``.

    Parameters
    ----------
    mechanism
        The mechanism (links, joints, actuators, damping, gravity).
    point_masses
        Lumped masses (kg) at nodes, by node name: a moving joint (a payload at the
        end-effector: ``{"C": 0.05}``) or an inner node of a link (``"L2.n1"``); each adds to
        the translational inertia of its node.

    Notes
    -----
    The elastic coordinates ``u`` are numbered by :mod:`flexlink.dynamics.dofs`. Use
    :meth:`rhs` for ``ẋ = f(x, τ)`` and :meth:`linearize` for the exact ``A = ∂f/∂x``,
    ``B = ∂f/∂τ``; both call the kernels of :mod:`flexlink.dynamics.compiled`, which take
    :attr:`data`.
    """

    def __init__(
        self, mechanism: Mechanism, point_masses: Mapping[str, float] | None = None
    ) -> None:
        self.mechanism = mechanism
        self.linkage = Linkage(mechanism)
        self.dofs: DofMap = build_dof_map(self.linkage)
        self.point_masses = self._check_point_masses(point_masses or {})
        self.n_u = self.dofs.n_free
        self.n_q = mechanism.n_q
        self.n_x = 2 * (self.n_u + self.n_q)
        self._data = self._pack()
        self.observables = self._default_observables()
        self._output_cache: dict[str, tuple[Observable | None, tuple]] = {}

    # ------------------------------------------------------------------ construction
    def _pack(self) -> ModelData:
        mech, lk, d = self.mechanism, self.linkage, self.dofs
        n_el = d.element_link.size
        m_loc, k_loc, x_loc = (np.zeros((n_el, 6, 6)) for _ in range(3))
        for e in range(n_el):
            link = mech.links[d.element_link[e]]
            rho_a = link.section.mass_per_length_kg_m
            ea = link.material.youngs_modulus_Pa * link.section.area_m2
            ej = link.material.youngs_modulus_Pa * link.section.second_moment_m4
            l = d.element_length[e]
            m_loc[e] = element_mass(rho_a, l)
            k_loc[e] = element_stiffness(ea, ej, l)
            x_loc[e] = element_gyroscopic(rho_a, l) - m_loc[e] @ OMEGA6
        # derivatives of Tᵀ a T with respect to the link angle: Tᵀ (Ω6 a − a Ω6) T
        dm_loc = OMEGA6 @ m_loc - m_loc @ OMEGA6
        dk_loc = OMEGA6 @ k_loc - k_loc @ OMEGA6
        dx_loc = OMEGA6 @ x_loc - x_loc @ OMEGA6
        hub = np.zeros(d.n_full)
        b_full = np.zeros((d.n_full, self.n_q))
        for j, act in enumerate(mech.actuators):
            hub[d.root_rotation[j]] += act.rotor_inertia_kg_m2
            b_full[d.root_rotation[j], j] = 1.0
        for node, mass in self.point_masses.items():
            hub[list(self._joint_translation(node))] += mass
        g_full = np.zeros(d.n_full)
        gvec = mech.gravity.vector
        g_full[d.kind == 0] = gvec[0]
        g_full[d.kind == 1] = gvec[1]
        kinematics = KinematicsData(
            n_links=np.int64(lk.n_links),
            actuated_links=lk.q_links,
            dependent_links=lk.dep_links,
            loop_offset=lk.loop_c,
            loop_weights=lk.loop_w,
            loop_dyad_links=lk.loop_dep,
            loop_branch=lk.loop_sign,
            dof_kind=d.kind,
            dof_point=d.point,
            dof_link=d.link,
            point_offset=d.point_c,
            point_weights=d.point_w,
        )
        slot, first = _kernels.mass_envelope(d.element_dofs, d.free, d.n_full, _mass_solve_order(d))
        fem = FemData(
            free_dofs=d.free,
            element_link=d.element_link,
            element_dofs=d.element_dofs,
            element_mass=m_loc,
            element_mass_source=_shared_matrices(d.element_link, m_loc),
            element_stiffness=k_loc,
            element_gyroscopic=x_loc,
            element_mass_dphi=dm_loc,
            element_stiffness_dphi=dk_loc,
            element_gyroscopic_dphi=dx_loc,
            lumped_inertia=hub,
            torque_map=b_full,
            gravity=g_full,
            free_slot=slot,
            coupled_first=first,
        )
        return ModelData(
            kinematics=kinematics,
            fem=fem,
            n_u=np.int64(self.n_u),
            n_q=np.int64(self.n_q),
            rayleigh_alpha=float(mech.rayleigh_alpha_per_s),
            rayleigh_beta=float(mech.rayleigh_beta_s),
        )

    @property
    def data(self) -> ModelData:
        """The model's data for the compiled kernels of :mod:`flexlink.dynamics.compiled`.

        Pass it to :func:`~flexlink.dynamics.compiled.rhs` and the other kernels, also from
        inside ``@njit`` code; its arrays are the model's own, for reading only.
        """
        return self._data

    def _default_observables(self) -> dict[str, Observable]:
        mech = self.mechanism
        obs: dict[str, Observable] = {}
        for ik, link in enumerate(mech.links):
            obs[f"{link.name}_mid_transverse"] = Observable(
                f"{link.name}_mid_transverse", "transverse", ik, 0.5 * link.length_m
            )
        for axis in "xy":
            name = f"end_effector_{axis}"
            obs[name] = Observable(name, axis, joint=mech.end_effector)
        return obs

    # ------------------------------------------------------------------ state helpers
    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the state entries: ``u1…``, ``q1…``, ``u1_dot…``, ``q1_dot…``."""
        u = self.dofs.free_names
        q = tuple(f"q{j + 1}" for j in range(self.n_q))
        return u + q + tuple(f"{n}_dot" for n in u + q)

    def state(
        self,
        q: np.ndarray | list[float],
        u: np.ndarray | None = None,
        qd: np.ndarray | list[float] | None = None,
        ud: np.ndarray | None = None,
    ) -> np.ndarray:
        """Assemble a state vector ``[u, q, u̇, q̇]`` (missing parts are zero)."""
        x = np.zeros(self.n_x)
        x[self.n_u : self.n_u + self.n_q] = finite_array(q, "q", self.n_q)
        if u is not None:
            x[: self.n_u] = finite_array(u, "u", self.n_u)
        if ud is not None:
            x[self.n_u + self.n_q : 2 * self.n_u + self.n_q] = finite_array(ud, "u_dot", self.n_u)
        if qd is not None:
            x[2 * self.n_u + self.n_q :] = finite_array(qd, "q_dot", self.n_q)
        return x

    def split(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(u, q, u̇, q̇)`` views of a state vector (or of the last axis of a state array)."""
        n, m = self.n_u, self.n_q
        return x[..., :n], x[..., n : n + m], x[..., n + m : 2 * n + m], x[..., 2 * n + m :]

    def _check(self, x: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = finite_array(x, "state x", self.n_x)
        tau = finite_array(tau, "torque", self.n_q)
        self.linkage.angles(x[self.n_u : self.n_u + self.n_q], order=0)
        return x, tau

    # ------------------------------------------------------------------ dynamics
    def rhs(self, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """State derivative ``ẋ = f(x, τ)``, inputs validated (the kernel is ``compiled.rhs``)."""
        x, tau = self._check(x, tau)
        return compiled.rhs(x, tau, self._data)

    def linearize(self, x: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact linearisation ``(A, B) = (∂f/∂x, ∂f/∂τ)`` at the state ``x`` and torque ``τ``."""
        x, tau = self._check(x, tau)
        return compiled.jacobian(x, tau, self._data)

    def energies(self, x: np.ndarray) -> tuple[float, float]:
        """``(kinetic, elastic)`` energy in J at state ``x``."""
        x = finite_array(x, "state x", self.n_x)
        return compiled.energies(x, self._data)

    # ------------------------------------------------------------------ matrices at rest
    def matrices(self, q: np.ndarray | list[float]) -> dict[str, np.ndarray]:
        """Well-posed matrices at configuration ``q`` (at rest).

        Returns ``mass`` (the coupled ``(n_u + n_q)²`` matrix of eq. 2), ``stiffness`` (``PᵀKP``),
        ``M_full``, ``K_full``, ``S`` (full ``∂r/∂q``) and ``P`` (``u_full = P u``).
        """
        q = finite_array(q, "q", self.n_q)
        ang = self.linkage.angles(q, order=1)
        kin, fem = self._data.kinematics, self._data.fem
        _, _, _, S, _, _ = _kernels._kinematics(q, kin, 1)
        M, K, _ = _kernels._assemble(ang.phi, np.zeros(ang.phi.size), fem, self.dofs.n_full)
        P = np.zeros((self.dofs.n_full, self.n_u))
        P[self.dofs.free, np.arange(self.n_u)] = 1.0
        return {
            "mass": _kernels._mass_matrix(M, S, self.dofs.free),
            "stiffness": P.T @ K @ P,
            "M_full": M,
            "K_full": K,
            "S": S,
            "P": P,
        }

    def static_deflection(self, q: np.ndarray | list[float], load: np.ndarray) -> np.ndarray:
        """Elastic displacements ``u`` under nodal forces ``load`` (full vector) with q locked."""
        mats = self.matrices(q)
        load = finite_array(load, "load", self.dofs.n_full)
        return np.linalg.solve(mats["stiffness"], mats["P"].T @ load)

    # ------------------------------------------------------------------ outputs
    def observable(self, name: str) -> Observable:
        """The named observable; valid names are the keys of :attr:`observables`."""
        if name not in self.observables:
            raise ParameterError(
                f"unknown elastic output {name!r}; valid: {', '.join(self.observables)} "
                f"or an elastic coordinate {self.dofs.free_names[0]}..{self.dofs.free_names[-1]}"
            )
        return self.observables[name]

    def check_output_name(self, name: str) -> None:
        """Raise :class:`ParameterError` unless ``name`` is an observable or elastic coordinate."""
        if name not in self.dofs.free_names and name not in self.dofs.free_labels:
            self.observable(name)

    def output_row(self, name: str, q: np.ndarray | list[float]) -> np.ndarray:
        """Row ``c`` with ``y = c · u`` for an observable or an elastic coordinate (``u18``)."""
        return self.output_rows((name,), q)[0]

    def output_rows(
        self, names: tuple[str, ...] | list[str], q: np.ndarray | list[float]
    ) -> np.ndarray:
        """Rows :meth:`output_row` of ``names`` at ``q``, one per name, ``(len(names), n_u)``.

        The link angles are computed once for all of them.
        """
        parts = [self._output_parts(name) for name in names]
        rows = np.empty((len(parts), self.n_u))
        phi = None
        for i, (link, const, cos_part, sin_part) in enumerate(parts):
            if link < 0:
                rows[i] = const
                continue
            if phi is None:
                phi = self.linkage.angles(q, order=0).phi
            rows[i] = np.cos(phi[link]) * cos_part + np.sin(phi[link]) * sin_part + const
        return rows

    def _output_parts(self, name: str) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """``(link, r0, rc, rs)`` with the row ``r0 + cos φ_link rc + sin φ_link rs`` of
        ``name`` (``link`` -1 and ``r0`` the row for a row independent of ``q``).

        A beam observable's row is the shape functions times the element's rotation
        ``blkdiag(R(φ)ᵀ, 1, R(φ)ᵀ, 1)``, affine in ``cos φ`` and ``sin φ``; the parts are computed
        once per name and kept while the name denotes the same observable.
        """
        obs = self.observables.get(name)
        cached = self._output_cache.get(name)
        if cached is not None and cached[0] is obs:
            return cached[1]
        parts = self._new_output_parts(name)
        self._output_cache[name] = (obs, parts)
        return parts

    def _new_output_parts(self, name: str) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """The parts :meth:`_output_parts` keeps, computed."""
        zero = np.zeros(self.n_u)
        d = self.dofs
        if name in d.free_names or name in d.free_labels:
            row = zero.copy()
            row[d.free_index(name)] = 1.0
            return -1, row, zero, zero
        obs = self.observable(name)
        full = np.zeros((3, d.n_full))
        if obs.kind in ("x", "y"):
            node = self._joint_translation(obs.joint)
            full[0, node[0 if obs.kind == "x" else 1]] = 1.0
            link = -1
        else:
            link = obs.link
            mech_link = self.mechanism.links[link]
            le = mech_link.length_m / mech_link.n_elements
            e = min(int(obs.s // le), mech_link.n_elements - 1)
            n = shape_functions(obs.s / le - e, le)[0 if obs.kind == "axial" else 1]
            const, cos_part, sin_part = np.zeros(6), np.zeros(6), np.zeros(6)
            for b in (0, 3):  # (n T)_b = c n_b − s n_{b+1}, (n T)_{b+1} = s n_b + c n_{b+1}
                cos_part[b : b + 2] = n[b : b + 2]
                sin_part[b : b + 2] = -n[b + 1], n[b]
                const[b + 2] = n[b + 2]
            nodes = d.node_dofs[link]
            dofs = np.concatenate((nodes[e], nodes[e + 1]))
            for k, part in enumerate((const, cos_part, sin_part)):
                np.add.at(full[k], dofs, part)
        free = full[:, d.free]
        return link, free[0].copy(), free[1].copy(), free[2].copy()

    def _check_point_masses(self, masses: Mapping[str, float]) -> dict[str, float]:
        ground = {j.name for j in self.mechanism.joints if j.ground is not None}
        nodes = [n[:-2] for n in self.dofs.labels if n.endswith(".x") and n[:-2] not in ground]
        out = {}
        for node, mass in masses.items():
            if node not in nodes:
                raise ParameterError(
                    f"point mass at {node!r}: not a moving node; valid: {', '.join(nodes)}"
                )
            out[node] = non_negative(mass, f"point mass at {node}")
        return out

    def _joint_translation(self, joint: str) -> tuple[int, int]:
        d = self.dofs
        for i, label in enumerate(d.labels):
            if label == f"{joint}.x":
                return i, i + 1
        raise ParameterError(f"no joint {joint!r}")


def _mass_solve_order(d: DofMap) -> np.ndarray:
    """The elastic coordinates in reverse Cuthill–McKee order of the elements' couplings.

    The coupled mass matrix is factored in this order: in the order of ``u`` a coupler's
    coordinates at the joint it shares sit far from its other nodes' (rows up to 46 columns
    wide at 8 elements per link, against 5 here).
    """
    slot = np.full(d.n_full, -1)
    slot[d.free] = np.arange(d.free.size)
    rows, cols = [], []
    for dofs in d.element_dofs:
        s = slot[dofs][slot[dofs] >= 0]
        rows.extend(np.repeat(s, s.size))
        cols.extend(np.tile(s, s.size))
    pattern = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(d.free.size,) * 2).tocsr()
    return np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), dtype=np.int64)


def _shared_matrices(element_link: np.ndarray, matrices: np.ndarray) -> np.ndarray:
    """Per element, the first element of its link with the same matrix (itself if none)."""
    source = np.arange(element_link.size, dtype=np.int64)
    for e in range(element_link.size):
        for f in range(e):
            if element_link[f] == element_link[e] and np.array_equal(matrices[f], matrices[e]):
                source[e] = f
                break
    return source
