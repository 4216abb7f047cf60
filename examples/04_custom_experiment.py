"""A custom experiment built in code: a straight line, a finer plant mesh, no sensor noise.

Run: ``python examples/04_custom_experiment.py``. The same settings could be written as a TOML
file and run with ``flexlink run FILE --out DIR``.
"""

from __future__ import annotations

from flexlink import Experiment
from flexlink.experiments import ExperimentConfig

DURATION_S = 0.15


def _fmt(values: list[float]) -> str:
    return ", ".join(f"{v:.4f}" for v in values)


def main() -> None:
    """Build, validate and briefly run the experiment; print a few metrics."""
    config = ExperimentConfig.model_validate(
        {
            "name": "line",
            "description": "horizontal 8 cm line, 3 elements per link in the plant",
            "plant": {"elements_per_link": 3},  # the prediction model keeps 2
            "trajectory": {"path": "line", "points_m": [[0.11, 0.50], [0.19, 0.50]]},
            "sensors": {"gauge_noise_m": 0.0},
            "controller": {"Hp": 5, "Hc": 5, "relinearize_every": 5},
            "simulation": {"settle_s": 0.1},
        }
    )  # unknown keys, wrong types and out-of-range values raise pydantic's ValidationError
    experiment = Experiment.load(config)
    m = experiment.run(duration=DURATION_S).metrics
    planned = experiment.trajectory.duration_s
    print(f"{config.name}: planned motion {planned:.3f} s, simulated {DURATION_S} s")
    print(f"plant {experiment.plant.n_u} elastic coordinates, model {experiment.prediction.n_u}")
    print(f"joint errors max {_fmt(m['joint_error_max_deg'])} deg (against the plan)")
    print(f"end-effector error max {m['cartesian_error_max_mm']:.3f} mm")
    print(f"controller step median {m['controller_step_ms']['median']:.2f} ms")


if __name__ == "__main__":
    main()
