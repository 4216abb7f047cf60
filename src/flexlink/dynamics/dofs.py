"""Numbering of the nodal coordinates of a meshed mechanism, and the selection of the free ones.

Links are meshed in order, each from its start joint to its end joint. At every node the
translations ``x, y`` (global frame) come first — once per joint, shared by the links that meet
there — then the rotation of that link at that node. The *full* vector holds all of them; the
elastic coordinates ``u`` are the free ones (``u_full = P u``): a ground pin has no elastic
translation, and a crank clamped to its motor has no elastic rotation at its root, so that ``q``
equals the motor angles. Free coordinates are named ``u1, u2, …`` in this order and carry a label
such as ``L2.n1.y`` (link L2, node 1, y) or ``B.x`` (joint B, x) or ``L1@B.rot``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexlink.mechanisms import Linkage

__all__ = ["DofMap", "build_dof_map"]

KIND_X, KIND_Y, KIND_ROT = 0, 1, 2


@dataclass(frozen=True)
class DofMap:
    """Degree-of-freedom map of a meshed mechanism (see the module docstring for the numbering).

    Attributes
    ----------
    kind, point, link
        Per full coordinate: 0/1/2 for x/y/rotation; the index of its point (translations) and
        of its link (rotations; -1 for translations).
    point_c, point_w
        Affine expressions of the ERLS points: ``position = c + Σ_k w_k e(φ_k)``.
    labels
        Label of every full coordinate.
    free
        Indices of the free (elastic) coordinates in the full vector.
    element_link, element_dofs, element_length
        Per beam element: its link, its six full coordinates, its length.
    node_dofs
        Per link, per node: the full coordinates ``(x, y, rot)`` of that node.
    root_rotation
        Per actuator: the full index of the clamped root rotation of its link.
    """

    kind: np.ndarray
    point: np.ndarray
    link: np.ndarray
    point_c: np.ndarray
    point_w: np.ndarray
    labels: tuple[str, ...]
    free: np.ndarray
    element_link: np.ndarray
    element_dofs: np.ndarray
    element_length: np.ndarray
    node_dofs: tuple[np.ndarray, ...]
    root_rotation: np.ndarray

    @property
    def n_full(self) -> int:
        """Number of full nodal coordinates."""
        return int(self.kind.size)

    @property
    def n_free(self) -> int:
        """Number of elastic coordinates ``u``."""
        return int(self.free.size)

    @property
    def free_names(self) -> tuple[str, ...]:
        """``u1, u2, …``: names of the elastic coordinates."""
        return tuple(f"u{i + 1}" for i in range(self.n_free))

    @property
    def free_labels(self) -> tuple[str, ...]:
        """Descriptive labels of the elastic coordinates, in the order of ``u``."""
        return tuple(self.labels[i] for i in self.free)

    def free_index(self, label_or_name: str) -> int:
        """Position in ``u`` of the elastic coordinate with this name (``u18``) or label."""
        names, labels = self.free_names, self.free_labels
        if label_or_name in names:
            return names.index(label_or_name)
        if label_or_name in labels:
            return labels.index(label_or_name)
        raise KeyError(label_or_name)


def build_dof_map(linkage: Linkage) -> DofMap:
    """Number the nodal coordinates of ``linkage.mechanism`` and select the free ones."""
    mech = linkage.mechanism
    kind: list[int] = []
    point: list[int] = []
    link_of: list[int] = []
    labels: list[str] = []
    pc: list[np.ndarray] = []
    pw: list[np.ndarray] = []
    fixed: set[int] = set()
    joint_translation: dict[str, tuple[int, int]] = {}
    ground = {j.name for j in mech.joints if j.ground is not None}
    actuated = {a.link for a in mech.actuators}
    root_rotation: dict[str, int] = {}
    node_dofs: list[np.ndarray] = []
    el_link: list[int] = []
    el_dofs: list[list[int]] = []
    el_len: list[float] = []

    def add(k: int, p: int, lk: int, label: str) -> int:
        kind.append(k)
        point.append(p)
        link_of.append(lk)
        labels.append(label)
        return len(kind) - 1

    for ik, link in enumerate(mech.links):
        n_el = link.n_elements
        nodes = []
        for j in range(n_el + 1):
            joint = link.start if j == 0 else link.end if j == n_el else None
            if joint is not None and joint in joint_translation:
                ix, iy = joint_translation[joint]
            else:
                c, w = (
                    linkage.joint_expression(joint)
                    if joint is not None
                    else linkage.link_point_expression(ik, link.length_m * j / n_el)
                )
                pc.append(c)
                pw.append(w)
                name = joint if joint is not None else f"{link.name}.n{j}"
                ix = add(KIND_X, len(pc) - 1, -1, f"{name}.x")
                iy = add(KIND_Y, len(pc) - 1, -1, f"{name}.y")
                if joint is not None:
                    joint_translation[joint] = (ix, iy)
                    if joint in ground:
                        fixed.update((ix, iy))
            rot_label = f"{link.name}@{joint}.rot" if joint is not None else f"{link.name}.n{j}.rot"
            ir = add(KIND_ROT, -1, ik, rot_label)
            if j == 0 and link.name in actuated:
                fixed.add(ir)
                root_rotation[link.name] = ir
            nodes.append([ix, iy, ir])
        node_dofs.append(np.array(nodes, dtype=np.int64))
        for j in range(n_el):
            el_link.append(ik)
            el_dofs.append(nodes[j] + nodes[j + 1])
            el_len.append(link.length_m / n_el)

    free = np.array([i for i in range(len(kind)) if i not in fixed], dtype=np.int64)
    return DofMap(
        kind=np.array(kind, dtype=np.int64),
        point=np.array(point, dtype=np.int64),
        link=np.array(link_of, dtype=np.int64),
        point_c=np.array(pc, dtype=float).reshape(-1, 2),
        point_w=np.array(pw, dtype=float).reshape(-1, linkage.n_links),
        labels=tuple(labels),
        free=free,
        element_link=np.array(el_link, dtype=np.int64),
        element_dofs=np.array(el_dofs, dtype=np.int64),
        element_length=np.array(el_len, dtype=float),
        node_dofs=tuple(node_dofs),
        root_rotation=np.array([root_rotation[a.link] for a in mech.actuators], dtype=np.int64),
    )
