"""The paper's experiment (Section 5), shortened: MPC + EKF on the flexible 5-R for 0.2 s.

Run: ``python examples/03_paper_experiment.py [OUT_DIR]``; the results (``run.nc``,
``metrics.json``) go to OUT_DIR (default: a temporary directory). ``flexlink paper`` runs the
whole experiment and writes the figures as well.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import flexlink

DURATION_S = 0.2


def _fmt(values: list[float]) -> str:
    return ", ".join(f"{v:.4f}" for v in values)


def main(out_dir: Path) -> None:
    """Run the first ``DURATION_S`` seconds of the paper experiment and write its results."""
    experiment = flexlink.Experiment.load("paper")  # validated, trajectory planned
    c = experiment.config.controller
    print(f"{experiment.config.name}: Ts = {1e3 * c.Ts_s:g} ms, Hp = {c.Hp}, Hc = {c.Hc}")
    result = experiment.run(duration=DURATION_S)
    metrics = result.metrics  # computed on the true plant, with the run's own settings
    print(f"simulated {metrics['simulated_s']:.3f} s in {metrics['wall_time_s']:.2f} s wall")
    print(f"joint errors max {_fmt(metrics['joint_error_max_deg'])} deg (against the plan)")
    print(f"end-effector error max {metrics['cartesian_error_max_mm']:.3f} mm")
    print(f"torques max {_fmt(metrics['torque_max_Nm'])} N m, QP failures {metrics['qp_failures']}")
    ds = result.dataset  # the recorded signals, labelled, in SI units
    print(f"{ds.sizes['time']} samples, {len(ds.data_vars)} variables")
    folder = result.save(out_dir, report=False)  # run.nc, metrics.json, figures
    print(f"written to {folder}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            main(Path(tmp))
