"""Kinematics of the equivalent rigid-link system (ERLS): positions, velocities, sensitivities."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.errors import KinematicsError
from flexlink.mechanisms._kernels import angle_derivatives, point_derivatives
from flexlink.mechanisms.topology import Mechanism
from flexlink.validation import finite_array

__all__ = ["LinkAngles", "Linkage"]

SINGULARITY_THRESHOLD = 0.05
"""Default smallest admissible ``|sin|`` of the angle between the two links of a closing dyad."""


@dataclass(frozen=True)
class LinkAngles:
    """Absolute link angles ``phi`` and derivatives ``J = ∂φ/∂q``, ``H``, ``T`` (orders 2, 3)."""

    phi: np.ndarray
    J: np.ndarray
    H: np.ndarray
    T: np.ndarray


class Linkage:
    """ERLS kinematics of a :class:`Mechanism` whose loops close with dyads.

    Every joint position is written as ``c + Σ_k w_k e(φ_k)`` by walking a spanning tree from the
    ground pins; every link that closes a loop gives a closure equation of the same form.

    Parameters
    ----------
    mechanism
        The mechanism; its ``assembly_modes`` choose the branch of each loop (default +1).
    """

    def __init__(self, mechanism: Mechanism) -> None:
        self.mechanism = mechanism
        links = mechanism.links
        self.link_names = tuple(k.name for k in links)
        self.n_links = len(links)
        index = {name: i for i, name in enumerate(self.link_names)}
        self.q_links = np.array([index[a.link] for a in mechanism.actuators], dtype=np.int64)
        self._joint_c: dict[str, np.ndarray] = {}
        self._joint_w: dict[str, np.ndarray] = {}
        closures = self._walk_tree()
        self.dep_links = np.array(
            [i for i in range(self.n_links) if i not in set(self.q_links.tolist())], dtype=np.int64
        )
        if len(self.dep_links) != 2 * len(closures):
            dof = self.n_links - 2 * len(closures)
            raise KinematicsError(
                f"{mechanism.name}: the linkage has {dof} degree(s) of freedom but "
                f"{mechanism.n_q} actuator(s); they must match"
            )
        self._order_loops(closures)
        modes = mechanism.assembly_modes or (1,) * len(closures)
        if len(modes) != len(closures):
            raise KinematicsError(
                f"{mechanism.name}: assembly_modes needs {len(closures)} sign(s), got {len(modes)}"
            )
        self.loop_sign = np.array(modes, dtype=float)

    def _walk_tree(self) -> list[tuple[np.ndarray, np.ndarray, str]]:
        mech = self.mechanism
        for j in mech.joints:
            if j.ground is not None:
                self._joint_c[j.name] = np.array(j.ground, dtype=float)
                self._joint_w[j.name] = np.zeros(self.n_links)
        closures: list[tuple[np.ndarray, np.ndarray, str]] = []
        used: set[int] = set()
        changed = True
        while changed:
            changed = False
            for i, link in enumerate(mech.links):
                if i in used:
                    continue
                known_s, known_e = link.start in self._joint_c, link.end in self._joint_c
                if known_s and not known_e:
                    self._set_joint(link.end, link.start, i, +link.length_m)
                elif known_e and not known_s:
                    self._set_joint(link.start, link.end, i, -link.length_m)
                elif not known_s:
                    continue
                else:
                    c = self._joint_c[link.start] - self._joint_c[link.end]
                    w = self._joint_w[link.start] - self._joint_w[link.end]
                    w[i] += link.length_m
                    closures.append((c, w, link.name))
                used.add(i)
                changed = True
        missing = [j.name for j in mech.joints if j.name not in self._joint_c]
        if missing:
            raise KinematicsError(f"{mech.name}: joints {missing} are not connected to the ground")
        return closures

    def _set_joint(self, name: str, known: str, link: int, signed_length: float) -> None:
        self._joint_c[name] = self._joint_c[known].copy()
        w = self._joint_w[known].copy()
        w[link] += signed_length
        self._joint_w[name] = w

    def _order_loops(self, closures: list[tuple[np.ndarray, np.ndarray, str]]) -> None:
        known = set(self.q_links.tolist())
        remaining = list(closures)
        ordered, pairs = [], []
        while remaining:
            for item in remaining:
                unknown = [k for k in np.flatnonzero(item[1]) if k not in known]
                if len(unknown) == 2:
                    ordered.append(item)
                    pairs.append(unknown)
                    known.update(unknown)
                    remaining.remove(item)
                    break
            else:
                raise KinematicsError(
                    f"{self.mechanism.name}: loops closed by {[r[2] for r in remaining]} do not "
                    "close with one dyad each; only dyad-closed linkages are supported"
                )
        n = len(ordered)
        self.loop_c = np.array([o[0] for o in ordered]).reshape(n, 2)
        self.loop_w = np.array([o[1] for o in ordered]).reshape(n, self.n_links)
        self.loop_dep = np.array(pairs, dtype=np.int64).reshape(n, 2)
        self.loop_closers = tuple(o[2] for o in ordered)
        for c, w, closer in ordered:
            sides = [("ground", float(np.hypot(*c)))] + [
                (self.link_names[k], abs(w[k])) for k in np.flatnonzero(w)
            ]
            name, longest = max(sides, key=lambda item: item[1])
            rest = sum(v for _, v in sides) - longest
            if longest > rest:
                raise KinematicsError(
                    f"{self.mechanism.name}: the chain cannot be assembled: in the loop closed by "
                    f"{closer} the {name} side of {longest:.6g} m exceeds the sum of the others "
                    f"({rest:.6g} m)"
                )

    # ----------------------------------------------------------------- expressions of points
    def joint_expression(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """``(c, w)`` with ``position = c + Σ_k w_k e(φ_k)`` for the joint called ``name``."""
        if name not in self._joint_c:
            raise KinematicsError(f"{self.mechanism.name}: no joint {name!r}")
        return self._joint_c[name].copy(), self._joint_w[name].copy()

    def link_point_expression(self, link: int, s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(c, w)`` of the ERLS point at distance ``s`` from the start of link number ``link``."""
        c, w = self.joint_expression(self.mechanism.links[link].start)
        w[link] += s
        return c, w

    # ----------------------------------------------------------------- evaluation
    def _check_q(self, q: np.ndarray | list[float]) -> np.ndarray:
        return finite_array(q, "q", length=self.mechanism.n_q, error=KinematicsError)

    def angles(self, q: np.ndarray | list[float], order: int = 1, check: bool = True) -> LinkAngles:
        """Link angles at ``q`` with derivatives up to ``order`` (1 to 3).

        Raises :class:`KinematicsError` when a loop cannot close or is singular (``check``).
        """
        qa = self._check_q(q)
        phi, J, H, T, closure = angle_derivatives(
            qa, self.n_links, self.q_links, self.dep_links, self.loop_c, self.loop_w,
            self.loop_dep, self.loop_sign, order,
        )  # fmt: skip
        if check:
            self._check_closure(qa, closure)
            self._check_singular(qa, phi)
        return LinkAngles(phi, J, H, T)

    def _check_closure(self, q: np.ndarray, closure: np.ndarray) -> None:
        for i, value in enumerate(closure):
            if abs(value) <= 1.0:
                continue
            a, b = (abs(self.loop_w[i, k]) for k in self.loop_dep[i])
            names = [self.link_names[k] for k in self.loop_dep[i]]
            phi = np.zeros(self.n_links)
            phi[self.q_links] = q
            known = [k for k in range(self.n_links) if k not in self.loop_dep[i]]
            p = -self.loop_c[i] - sum(
                self.loop_w[i, k] * np.array([np.cos(phi[k]), np.sin(phi[k])]) for k in known
            )
            d = float(np.hypot(*p))
            lo, hi = abs(a - b), a + b
            off = d - hi if d > hi else lo - d
            raise KinematicsError(
                f"{self.mechanism.name}: the loop cannot close at q = "
                f"{np.degrees(q).round(4).tolist()} deg: links {names[0]} and {names[1]} must "
                f"span {d:.6g} m but can only span [{lo:.6g}, {hi:.6g}] m (off by {off:.3g} m)"
            )

    def _check_singular(self, q: np.ndarray, phi: np.ndarray) -> None:
        measures = self.singularity_measures_from_angles(phi)
        for i, value in enumerate(measures):
            if value < SINGULARITY_THRESHOLD:
                names = [self.link_names[k] for k in self.loop_dep[i]]
                raise KinematicsError(
                    f"{self.mechanism.name}: q = {np.degrees(q).round(4).tolist()} deg is "
                    f"(near) singular: |sin| of the angle between {names[0]} and {names[1]} is "
                    f"{value:.3g}, must be >= {SINGULARITY_THRESHOLD}"
                )

    def singularity_measures_from_angles(self, phi: np.ndarray) -> np.ndarray:
        """``|sin|`` of the angle between the links that close each loop (0 at a singularity)."""
        return np.array([abs(np.sin(phi[kb] - phi[ka])) for ka, kb in self.loop_dep])

    def singularity_measures(self, q: np.ndarray | list[float]) -> np.ndarray:
        """``|sin|`` of the angle between the two links closing each loop at ``q``."""
        return self.singularity_measures_from_angles(self.angles(q, order=0, check=False).phi)

    def points(
        self, q: np.ndarray | list[float], expressions: list[tuple[np.ndarray, np.ndarray]],
        order: int = 1,
    ) -> tuple[np.ndarray, ...]:  # fmt: skip
        """Positions of affine points at ``q`` and derivatives up to ``order`` (see kernels)."""
        ang = self.angles(q, order=order)
        pc = np.array([e[0] for e in expressions]).reshape(-1, 2)
        pw = np.array([e[1] for e in expressions]).reshape(-1, self.n_links)
        return point_derivatives(pc, pw, ang.phi, ang.J, ang.H, ang.T, order)

    def joint_positions(self, q: np.ndarray | list[float]) -> dict[str, np.ndarray]:
        """Positions (m) of every joint of the ERLS at ``q``."""
        names = [j.name for j in self.mechanism.joints]
        p = self.points(q, [self.joint_expression(n) for n in names], order=0)[0]
        return {n: p[i] for i, n in enumerate(names)}

    def end_effector(self, q: np.ndarray | list[float]) -> np.ndarray:
        """End-effector position (m) of the ERLS at ``q``."""
        ee = self.joint_expression(self.mechanism.end_effector)
        return self.points(q, [ee], order=0)[0][0]

    def end_effector_sensitivity(self, q: np.ndarray | list[float]) -> np.ndarray:
        """``S_C(q) = ∂C/∂q`` (2 × n_q): how crank angles move the end-effector (m/rad)."""
        ee = self.joint_expression(self.mechanism.end_effector)
        return self.points(q, [ee], order=1)[1][0]

    def end_effector_motion(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """End-effector position, velocity and acceleration for ``q``, ``q̇``, ``q̈``."""
        ee = self.joint_expression(self.mechanism.end_effector)
        p, dp, ddp, _ = self.points(q, [ee], order=2)
        qd = np.asarray(qd, dtype=float)
        vel = dp[0] @ qd
        acc = dp[0] @ np.asarray(qdd, dtype=float) + np.einsum("iab,a,b->i", ddp[0], qd, qd)
        return p[0], vel, acc
