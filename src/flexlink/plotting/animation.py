"""Animation of a closed-loop run: the flexible mechanism moving along its path.

Every frame draws the true plant at one recorded sample: each link's deformed centre line with the
elastic displacements magnified ``scale`` times, computed from the beam shape functions of its
elements (so the links bend between the nodes instead of being straight segments), the rigid-link
system (ERLS) faintly behind it, the planned end-effector path and the true end-effector path
traced up to that sample (true = ERLS plus the real, not magnified, elastic displacement).

The deflected centre line of an element at the normalised abscissa ``ξ`` is

``p(ξ) = r_start + ξ l e(φ) + K R(φ) N(ξ) T(φ) u_e``

with ``r_start`` the ERLS position of its first node, ``l`` its length, ``φ`` the angle of its link,
``N`` the shape functions (:func:`flexlink.fem.shape_functions`), ``T = blkdiag(Rᵀ, 1, Rᵀ, 1)``
(:func:`flexlink.fem.rotation_transform`), ``u_e`` its six full elastic nodal coordinates and ``K``
the magnification.

GIFs are written with Pillow (installed with matplotlib); MP4 needs ``ffmpeg`` on the ``PATH``. The
file is written to a temporary file in the target directory, then moved into place.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import xarray as xr
from matplotlib import animation

from flexlink.atomic import atomic_path
from flexlink.dynamics import ERLSModel
from flexlink.errors import ConfigurationError
from flexlink.fem import shape_functions
from flexlink.results.compare import reference_end_effector

__all__ = [
    "ANIMATION_FORMATS",
    "animate_run",
    "check_animation_target",
    "deformed_links",
    "frame_indices",
]

ANIMATION_FORMATS = (".gif", ".mp4")
"""File suffixes :func:`animate_run` can write."""


def check_animation_target(out: str | os.PathLike[str]) -> str:
    """Check that ``out`` names a format that can be written here; return its suffix.

    Raises
    ------
    ConfigurationError
        If the suffix is neither ``.gif`` nor ``.mp4``, or it is ``.mp4`` and ffmpeg is missing.
    """
    suffix = Path(out).suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise ConfigurationError(
            f"cannot write {str(out)!r}: the animation file must end in .gif or .mp4"
        )
    if suffix == ".mp4" and not animation.writers.is_available("ffmpeg"):
        raise ConfigurationError(
            "writing .mp4 needs ffmpeg, which is not installed; write a GIF instead "
            "(a .gif file, which needs only Pillow)"
        )
    return suffix


def frame_indices(n_samples: int, every: int) -> np.ndarray:
    """Samples shown as frames: ``0, every, 2·every, …`` (``ceil(n_samples / every)`` frames)."""
    if every < 1:
        raise ConfigurationError(f"every must be >= 1 sample, got {every}")
    return np.arange(0, int(n_samples), int(every), dtype=np.int64)


def _link_angles(model: ERLSModel, q: np.ndarray) -> np.ndarray:
    """Link angles ``(N, n_links)`` at every crank-angle sample (no singularity check)."""
    return np.array(
        [model.linkage.angles(qk, order=0, check=False).phi for qk in q], dtype=float
    ).reshape(q.shape[0], -1)


def deformed_links(
    model: ERLSModel,
    q: np.ndarray,
    u: np.ndarray,
    scale: float = 1.0,
    points_per_element: int = 10,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Centre lines of every link, deflected by ``scale`` times the elastic displacements.

    Parameters
    ----------
    model
        The plant model the states belong to.
    q
        Crank angles (rad), ``(N, n_q)`` (or ``(n_q,)`` for one configuration).
    u
        Elastic coordinates (the free ones, m and rad), ``(N, n_u)`` (or ``(n_u,)``).
    scale
        Magnification of the elastic displacements (``0`` draws the rigid-link system).
    points_per_element
        Points evaluated along every element (``>= 2``; the element ends included).

    Returns
    -------
    deformed, rigid : list of numpy.ndarray
        Per link, ``(N, n_points, 2)`` global positions (m) from its start joint to its end
        joint: the deflected centre line and the ERLS one. Consecutive elements share a node.
    """
    q = np.asarray(q, dtype=float).reshape(-1, model.n_q)
    u = np.asarray(u, dtype=float).reshape(-1, model.n_u)
    if q.shape[0] != u.shape[0]:
        raise ConfigurationError(f"q has {q.shape[0]} samples, u has {u.shape[0]}")
    if points_per_element < 2:
        raise ConfigurationError(f"points_per_element must be >= 2, got {points_per_element}")
    d = model.dofs
    n = q.shape[0]
    phi = _link_angles(model, q)
    cos, sin = np.cos(phi), np.sin(phi)
    e = np.stack((cos, sin), axis=-1)  # (N, n_links, 2)
    points = d.point_c[None] + np.einsum("pk,nkd->npd", d.point_w, e)  # ERLS points
    u_full = np.zeros((n, d.n_full))
    u_full[:, d.free] = u
    xi = np.linspace(0.0, 1.0, points_per_element)
    n_links = len(model.mechanism.links)
    deformed: list[list[np.ndarray]] = [[] for _ in range(n_links)]
    rigid: list[list[np.ndarray]] = [[] for _ in range(n_links)]
    for el in range(d.element_link.size):
        k = int(d.element_link[el])
        dofs = d.element_dofs[el]
        length = float(d.element_length[el])
        c, s = cos[:, k, None], sin[:, k, None]  # (N, 1)
        ue = u_full[:, dofs]  # (N, 6) global nodal coordinates
        loc = ue.copy()  # T u_e: translations into the link frame, rotations unchanged
        for a in (0, 3):
            loc[:, a] = c[:, 0] * ue[:, a] + s[:, 0] * ue[:, a + 1]
            loc[:, a + 1] = -s[:, 0] * ue[:, a] + c[:, 0] * ue[:, a + 1]
        w = np.einsum("mij,nj->nmi", shape_functions(xi, length), loc)  # (N, m, 2) local
        glob = np.stack((c * w[..., 0] - s * w[..., 1], s * w[..., 0] + c * w[..., 1]), axis=-1)
        start = points[:, d.point[dofs[0]]]  # (N, 2)
        erls = start[:, None, :] + (xi * length)[None, :, None] * e[:, None, k, :]
        first = 0 if not rigid[k] else 1  # the shared node is already in the previous element
        rigid[k].append(erls[:, first:])
        deformed[k].append((erls + scale * glob)[:, first:])
    return (
        [np.concatenate(parts, axis=1) for parts in deformed],
        [np.concatenate(parts, axis=1) for parts in rigid],
    )


def _save_animation(anim: animation.FuncAnimation, target: Path, fps: int, dpi: int) -> Path:
    """Write ``anim`` to a temporary file next to ``target``, then os.replace it."""
    suffix = target.suffix.lower()
    if suffix == ".gif":
        writer: animation.AbstractMovieWriter = animation.PillowWriter(fps=fps)
    else:
        writer = animation.FFMpegWriter(fps=fps, extra_args=["-pix_fmt", "yuv420p"])
    with atomic_path(target, suffix=suffix) as tmp:
        anim.save(tmp, writer=writer, dpi=dpi)
    return target


def animate_run(
    dataset: xr.Dataset,
    model: ERLSModel,
    out: str | os.PathLike[str],
    scale: float = 50.0,
    fps: int = 25,
    every: int = 10,
    points_per_element: int = 10,
    dpi: int = 100,
) -> int:
    """Write an animation (GIF or MP4) of a recorded closed-loop run.

    Parameters
    ----------
    dataset
        The run's time series (:func:`flexlink.results.closed_loop_io.read_closed_loop`).
    model
        The plant model the run was simulated with
        (:func:`flexlink.results.compare.plant_model`).
    out
        Target file, ``.gif`` (Pillow) or ``.mp4`` (ffmpeg); its directory is created if missing.
    scale
        Magnification of the elastic deflection (``> 0``; ``1`` is the true scale).
    fps
        Frames per second of the file.
    every
        Draw every ``every``-th recorded sample (``1``: all).
    points_per_element
        Points per beam element along the drawn centre lines.
    dpi
        Resolution of the frames (the figure is 6.4 × 6.6 in).

    Returns
    -------
    int
        The number of frames written (``ceil(n_samples / every)``).

    Raises
    ------
    ConfigurationError
        For a bad format, missing ffmpeg, a run without samples or out-of-range settings.
    """
    target = Path(out)
    check_animation_target(target)
    if not (np.isfinite(scale) and scale > 0):
        raise ConfigurationError(f"scale must be a finite number > 0, got {scale}")
    if fps < 1:
        raise ConfigurationError(f"fps must be >= 1, got {fps}")
    t = np.asarray(dataset["time"].values, dtype=float)
    if t.size == 0:
        raise ConfigurationError("the run has no samples to animate")
    frames = frame_indices(t.size, every)
    x = np.asarray(dataset["x_true"].values, dtype=float)
    u, q, _, _ = model.split(x)
    shapes, rigid = deformed_links(model, q[frames], u[frames], scale, points_per_element)
    reference = reference_end_effector(model, dataset)
    traced = np.asarray(dataset["end_effector_true"].values, dtype=float)
    mech = model.mechanism
    ground = np.array([j.ground for j in mech.joints if j.ground is not None], dtype=float)

    every_point = np.concatenate([s.reshape(-1, 2) for s in shapes] + [reference, traced])
    every_point = every_point[np.all(np.isfinite(every_point), axis=1)]
    lo, hi = every_point.min(axis=0), every_point.max(axis=0)
    margin = 0.06 * max(float(np.max(hi - lo)), 1e-3)

    fig, ax = plt.subplots(figsize=(6.4, 6.6), layout="constrained")
    ax.set_aspect("equal")
    ax.set_xlim(lo[0] - margin, hi[0] + margin)
    ax.set_ylim(lo[1] - margin, hi[1] + margin)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.plot(reference[:, 0], reference[:, 1], color="0.3", linestyle="--", linewidth=1.0,
            label="planned end-effector path")  # fmt: skip
    (trace,) = ax.plot([], [], color="tab:red", linewidth=1.2, label="true end-effector path")
    colors = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:olive")
    rigid_lines = [
        ax.plot([], [], color="0.6", linewidth=1.0, linestyle=":", label=rigid_label)[0]
        for rigid_label in ["rigid links (ERLS)"] + [None] * (len(shapes) - 1)
    ]
    link_lines = [
        ax.plot([], [], color=colors[i % len(colors)], linewidth=2.5, solid_capstyle="round",
                label=f"link {link.name}")[0]
        for i, link in enumerate(mech.links)
    ]  # fmt: skip
    (joints,) = ax.plot([], [], "o", color="white", markeredgecolor="black", markersize=6,
                        zorder=5)  # fmt: skip
    (tip,) = ax.plot([], [], "o", color="tab:red", markersize=6, zorder=6)
    if ground.size:
        ax.plot(ground[:, 0], ground[:, 1], "^", color="black", markersize=10, zorder=4)
    label = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left",
                    family="monospace")  # fmt: skip
    fig.legend(loc="outside lower center", ncols=4, fontsize="small", frameon=False)
    ax.set_title(f"{mech.name}: elastic deflection magnified ×{scale:g}")
    ee = mech.end_effector
    ee_link = next(i for i, link in enumerate(mech.links) if ee in (link.start, link.end))
    ee_end = -1 if mech.links[ee_link].end == ee else 0

    def draw(i: int) -> list:
        k = int(frames[i])
        for line, shape in zip(link_lines, shapes, strict=True):
            line.set_data(shape[i, :, 0], shape[i, :, 1])
        for line, shape in zip(rigid_lines, rigid, strict=True):
            line.set_data(shape[i, :, 0], shape[i, :, 1])
        ends = np.array([p for s in shapes for p in (s[i, 0], s[i, -1])])
        joints.set_data(ends[:, 0], ends[:, 1])
        tip_point = shapes[ee_link][i, ee_end]
        tip.set_data([tip_point[0]], [tip_point[1]])
        trace.set_data(traced[: k + 1, 0], traced[: k + 1, 1])
        label.set_text(f"t = {t[k]:.3f} s")
        return [*link_lines, *rigid_lines, joints, tip, trace, label]

    anim = animation.FuncAnimation(fig, draw, frames=frames.size, interval=1000.0 / fps,
                                   blit=False, repeat=False)  # fmt: skip
    try:
        _save_animation(anim, target, fps, dpi)
    finally:
        plt.close(fig)
    return int(frames.size)
