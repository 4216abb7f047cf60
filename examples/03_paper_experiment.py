"""The paper's experiment (Section 5), shortened: MPC + EKF on the flexible 5-R for 0.2 s.

Run: ``python examples/03_paper_experiment.py [OUT_DIR]``; the results (``run.nc``,
``metrics.json``) go to OUT_DIR (default: a temporary directory). ``flexlink paper`` runs the
whole experiment and writes the figures as well.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import xarray as xr

from flexlink.experiments import load_experiment, paper_experiment_path, run_experiment
from flexlink.results.closed_loop_io import write_closed_loop
from flexlink.results.metrics import compute_metrics

DURATION_S = 0.2


def _fmt(values: list[float]) -> str:
    return ", ".join(f"{v:.4f}" for v in values)


def main(out_dir: Path) -> None:
    """Run the first ``DURATION_S`` seconds of the paper experiment and write its results."""
    config = load_experiment(paper_experiment_path())  # validated, trajectory planned
    c = config.controller
    print(f"{config.name}: Ts = {1e3 * c.Ts_s:g} ms, Hp = {c.Hp}, Hc = {c.Hc}")
    experiment, result = run_experiment(config, duration_s=DURATION_S)
    metrics = compute_metrics(result, experiment.plant, experiment.trajectory, c.Ts_s, c.Hp, c.Hc)
    print(f"simulated {metrics['simulated_s']:.3f} s in {metrics['wall_time_s']:.2f} s wall")
    print(f"joint errors max {_fmt(metrics['joint_error_max_deg'])} deg")
    print(f"end-effector error max {metrics['cartesian_error_max_mm']:.3f} mm")
    print(f"torques max {_fmt(metrics['torque_max_Nm'])} N m, QP failures {metrics['qp_failures']}")
    nc, js = write_closed_loop(
        result, experiment.plant, experiment.prediction, out_dir,
        config.model_dump(mode="json"), metrics,
    )  # fmt: skip
    with xr.open_dataset(nc) as ds:  # the recorded signals, labelled, in SI units
        print(f"{nc.name}: {ds.sizes['time']} samples, {len(ds.data_vars)} variables; {js.name}")


if __name__ == "__main__":
    if len(sys.argv) > 1:
        main(Path(sys.argv[1]))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            main(Path(tmp))
