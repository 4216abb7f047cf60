"""The paper's flexible 5-R: build the ERLS model, natural frequencies, a linearised model.

Run: ``python examples/01_model_and_modes.py`` (the first run compiles the model kernels with
numba, about a minute; they are cached afterwards).
"""

from __future__ import annotations

import numpy as np

from flexlink.dynamics import ERLSModel, linearize_model, modal_analysis
from flexlink.mechanisms import build_mechanism, inverse_kinematics
from flexlink.params import load_parameter_set


def main() -> None:
    """Print the model size, the lowest natural frequencies and the linear model's poles."""
    params = load_parameter_set("paper-5r")  # Table 1 of the paper
    model = ERLSModel(build_mechanism("five-bar", params, n_elements=2))
    print(f"five-bar: {model.n_u} elastic coordinates, {model.n_x} states")

    # end-effector at the centre of the paper's circle, default working mode (elbows out)
    q = inverse_kinematics(model.linkage, (0.15, 0.51))
    print(f"q = {np.degrees(q).round(2)} deg, end-effector at {model.linkage.end_effector(q)} m")

    for condition in ("locked", "free"):
        freqs = modal_analysis(model, q, condition).frequencies_hz
        print(f"motors {condition:6s}: lowest frequencies {freqs[:4].round(2)} Hz")

    # the model linearised at rest (continuous time, labelled states, inputs and outputs)
    lin = linearize_model(model, q)
    print(lin, "outputs:", ", ".join(lin.output_names))
    poles = np.linalg.eigvals(lin.A)
    slowest = poles[poles.imag > 1e-6]
    slowest = slowest[np.argsort(np.abs(slowest))][:2]
    for p in slowest:
        zeta = -p.real / abs(p)
        print(f"pole {p:.2f} 1/s: {abs(p) / (2 * np.pi):.2f} Hz, damping ratio {zeta:.4f}")
    discrete = lin.discretize(1e-3)  # zero-order hold, Ts = 1 ms
    print(
        f"discrete (Ts = 1 ms): spectral radius {np.max(np.abs(np.linalg.eigvals(discrete.A))):.6f}"
    )
    try:
        sys = lin.to_statespace()  # python-control, if installed
    except ImportError:
        print("python-control not installed: pip install 'flexlink[control]'")
    else:
        print(f"control.StateSpace: inputs {sys.input_labels}, {sys.nstates} states")


if __name__ == "__main__":
    main()
