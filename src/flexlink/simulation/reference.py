"""The reference preview: the MPC's reference over its horizon, evaluated ahead of the loop."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from flexlink.planning import Trajectory

__all__ = ["ReferenceLookahead"]


class ReferenceLookahead:
    """The MPC's reference ``r(k+1) … r(k+Hp)`` per sample, evaluated a chunk of samples ahead.

    Row ``i`` of sample ``k`` is the planned joint angles at ``k·Ts + Ts·(i+1)`` (the times of
    :meth:`Trajectory.preview`), zero for the elastic outputs. One vectorised evaluation per
    chunk, done after a torque went out, replaces a spline evaluation on the critical path.

    Parameters
    ----------
    trajectory : Trajectory
        The planned joint motion.
    Hp : int
        Prediction horizon (rows per sample).
    Ts : float
        Sample time, s.
    n_z : int
        Number of controlled outputs; the joint angles fill the first columns.
    chunk : int
        Samples evaluated at once.
    rows : callable, optional
        ``rows(t)`` → the reference rows at the times ``t``, shape (len(t), n_z), in place of
        the planned joint angles (e.g. :meth:`~flexlink.planning.bending_compensation.
        BendingCompensation.rows`).
    """

    def __init__(
        self,
        trajectory: Trajectory,
        Hp: int,
        Ts: float,
        n_z: int,
        chunk: int = 256,
        rows: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self._traj, self._Hp, self._Ts, self._n_z, self._chunk = trajectory, Hp, Ts, n_z, chunk
        self._rows = rows
        self._k0, self._table = 0, np.zeros((0, Hp, n_z))

    def at(self, k: int) -> np.ndarray:
        """The (Hp, n_z) reference of sample ``k`` (a view: do not modify)."""
        self.prefetch(k)
        return self._table[k - self._k0]

    def prefetch(self, k: int) -> None:
        """Make sure sample ``k`` is in the table (evaluating the chunk that starts at ``k``)."""
        if self._k0 <= k < self._k0 + self._table.shape[0]:
            return
        ks = np.arange(k, k + self._chunk)
        t = (ks * self._Ts)[:, None] + self._Ts * np.arange(1, self._Hp + 1)[None, :]
        if self._rows is not None:
            table = self._rows(t.reshape(-1)).reshape(self._chunk, self._Hp, self._n_z)
        else:
            q = self._traj.sample(t.reshape(-1)).q.reshape(self._chunk, self._Hp, -1)
            table = np.zeros((self._chunk, self._Hp, self._n_z))
            table[:, :, : q.shape[2]] = q
        self._k0, self._table = k, table
