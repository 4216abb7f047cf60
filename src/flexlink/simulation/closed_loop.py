"""The one closed-loop runner: plant, sensors, an estimator and a controller with a preview.

The runner knows the controller and the estimator by their step protocols only
(:mod:`flexlink.control.protocol`, :mod:`flexlink.estimation.protocol`); the experiment's
registry builds them (the paper's are the EKF and the MPC, whose steps are described below).

Step order at every sample ``t_k = k·Ts``:

1. the sensors measure the true plant state (encoders quantised, gauges noisy);
2. the EKF updates its prediction with the measurement (it predicted over the last interval,
   with the torque that was applied, after that torque went out — off the critical path; the
   covariance half of this update is deferred there too);
3. the MPC computes the torque from the estimate and the planned joint angles over the horizon
   (``r(k+1) … r(k+Hp)``; zero for the elastic outputs), with the prediction model in force;
4. every ``relinearize_every`` samples the prediction model is linearised at this estimate and
   the torque held over the last interval (a consistent pair: that torque produced this state.
   The Jacobian's q-columns carry the elastic accelerations; linearising with the torque just
   computed instead, a step the stiff elastic modes have not followed yet, made 30-sample
   predictions 30× worse and a 30-sample horizon diverge), discretised with a zero-order hold
   (``A_d = e^{A Ts}``, ``B_d = ∫₀^Ts e^{Aτ} dτ B``) and its QP matrices built — in a worker
   thread while the plant runs (``LoopSettings.background``) — and put in force, in the
   controller and in the estimator when they predict with it,
   ``model_latency_steps`` samples later. The worker is started after the torque went out and
   the loop waits for it before the next measurement: its slack is the rest of the sample, so it
   never holds the GIL while the next step runs (sharing it, 4–8 % of the paper run's steps
   waited for the GIL or the worker's result, for up to 10 ms). Each sample then starts by
   yielding the processor, as a controller woken at the sample instant would;
5. the plant is integrated over ``[t_k, t_k+1]`` with that torque held (or the previous one with a
   one-sample computation delay). A controller may instead return one row of torques per equal
   sub-interval of the sample (the drive smoothing the input filter's output in
   ``input_smoothing_substeps`` steps per sample); each is then held over its sub-interval, and
   the record keeps their mean.

The EKF's process model is the nonlinear ERLS model integrated over ``Ts`` by its ``substeps``
ROS2 steps, with the iteration matrix from the exact Jacobian at the estimate, recomputed at every
prediction as the plant does; its covariance is propagated with ``F = A_d``. Reusing the last
linearisation's iteration matrix instead (the W-method stays second order with a stale Jacobian)
mispredicted the fast elastic modes as the mechanism sped up: the NIS rose from 3.5 to 25 and
the joint errors doubled. A stale exponential Euler step ``x + Γ f(x)`` was worse (NIS ≈ 10³).

The prediction model, its linearisation and its process model are
:class:`~flexlink.simulation.prediction.PredictionModel`; the reference over the horizon is
:class:`~flexlink.simulation.reference.ReferenceLookahead`; the calls into the controller and
the estimator, and the checks of a user-supplied one's results, are
:class:`~flexlink.simulation.user_code.Boundary`. This module holds the runner, its settings
(:class:`LoopSettings`) and its record (:class:`ClosedLoopResult`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import wait as wait_for
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from flexlink.control.inertia_adaptation import InertiaAdaptation
from flexlink.control.protocol import Controller, ModelBasedController
from flexlink.dynamics import ERLSModel
from flexlink.errors import FlexlinkError, ParameterError, SimulationError, UserCodeError
from flexlink.estimation.protocol import Estimator, ModelBasedEstimator
from flexlink.planning import Trajectory
from flexlink.planning.bending_compensation import BendingCompensation
from flexlink.planning.planned_motion import PlannedMotion
from flexlink.simulation.conditions import PlantConditions
from flexlink.simulation.divergence import DivergenceCheck
from flexlink.simulation.loop_settings import ELASTIC_REFERENCES, LoopSettings
from flexlink.simulation.plant import PlantSimulator
from flexlink.simulation.prediction import Linearization, PredictionModel
from flexlink.simulation.reference import ReferenceLookahead
from flexlink.simulation.sensors import Sensors, SensorSettings
from flexlink.simulation.user_code import Boundary, EstimateRecord, StepRecord
from flexlink.validation import positive

__all__ = [
    "ELASTIC_REFERENCES",
    "MAX_SAMPLES",
    "MAX_STEPS_PER_SAMPLE",
    "SAMPLE_PARTS",
    "STEP_PARTS",
    "ClosedLoopResult",
    "LoopSettings",
    "check_run_size",
    "run_closed_loop",
]


MAX_SAMPLES = 300_000
"""Most controller samples of one run (5 min at 1 kHz): every sample records about 1 kB, and a
longer run would take hours of wall time; split longer studies into runs."""
MAX_STEPS_PER_SAMPLE = 10_000
"""Most integrator steps per controller sample (e.g. 0.1 µs steps at Ts = 1 ms)."""
STEP_PARTS: tuple[str, ...] = (
    "ekf_update", "model_swap", "reference", "qp_formation", "qp_solve", "relinearize",
)  # fmt: skip
"""Parts of the controller step, in order, recorded in :attr:`ClosedLoopResult.step_parts_s`:
the EKF update, putting a new model in force, the reference lookup, the MPC step without its QP
solve (QP vector formation, checks, clipping), the QP solve call, and the relinearisation when
it runs on the loop's thread (``LoopSettings.background`` off; else only preparing the job)."""
SAMPLE_PARTS: tuple[str, ...] = ("sensors", "controller", "plant", "prediction", "rest")
"""Parts of a whole sample's wall time, recorded in :attr:`ClosedLoopResult.sample_parts_s`: the
measurement, the controller step (its :data:`STEP_PARTS`), the plant's integration over the
sample, the estimator's prediction, and the rest (recording, the reference's next chunk, the
divergence check, waiting for the worker, the inertia adaptation)."""


@dataclass
class ClosedLoopResult:
    """Everything a closed-loop run recorded, one row per sample ``t_k``.

    ``x_true`` is the plant state, ``x_hat`` the EKF estimate (prediction-model coordinates),
    ``q_ref`` / ``qd_ref`` the crank reference the controller was given (the planned joint
    motion, shifted by ``LoopSettings.bending_compensation`` if any), ``q_plan`` the planned
    crank angles (``None``: ``q_ref``), ``y`` the measurements, ``tau`` the applied
    torques, and per step the QP status, its iterations, the controller time (the critical path
    from measurement to torque: EKF update, putting a new model in force, QP; the EKF's
    prediction and the background relinearisation run after the torque is out), the normalised
    innovation squared and the trace of the EKF covariance.

    ``inertia_error`` holds, with the inertia adaptation, the estimated fraction per motor at
    each sample, of which the motors get all but the dead zone
    (:mod:`flexlink.control.inertia_adaptation`; empty without it).

    ``step_parts_s`` splits each controller time into the :data:`STEP_PARTS` (they add up to
    ``step_time_s``), plus ``"qp_solver"``: the time the QP solver itself reports, inside
    ``"qp_solve"`` (NaN when it reports none). ``sample_parts_s`` splits each sample's wall time
    into the :data:`SAMPLE_PARTS` (samples the run stopped in are left out).
    """

    t: np.ndarray
    x_true: np.ndarray
    x_hat: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    y: np.ndarray
    innovation: np.ndarray
    tau: np.ndarray
    qp_status: np.ndarray
    qp_iterations: np.ndarray
    step_time_s: np.ndarray
    nis: np.ndarray
    trace_p: np.ndarray
    y_names: tuple[str, ...]
    z_names: tuple[str, ...]
    qp_failures: int
    completed: bool
    message: str
    trajectory_duration_s: float
    wall_time_s: float
    metadata: dict = field(default_factory=dict)
    step_parts_s: dict[str, np.ndarray] = field(default_factory=dict)
    sample_parts_s: dict[str, np.ndarray] = field(default_factory=dict)
    inertia_error: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    q_plan: np.ndarray | None = None

    @property
    def planned_q(self) -> np.ndarray:
        """The planned crank angles: ``q_plan``, or ``q_ref`` where none was recorded."""
        return self.q_ref if self.q_plan is None else self.q_plan


def _wait_for_sample_instant() -> None:
    """Where a real-time controller sleeps until the next sample: give up the processor.

    The simulated loop runs back to back, so on a loaded machine the scheduler preempted the
    loop's thread at random points, 1–4 % of the controller steps for milliseconds. A controller
    woken at each sample instant starts its step with a fresh time slice; yielding here does the
    same. It costs nothing when no other thread or process waits for the processor.
    """
    if _sched_yield is not None:
        _sched_yield()


_sched_yield = getattr(os, "sched_yield", None)


def check_run_size(
    duration_s: float, Ts: float, step_s: float, duration_name: str = "duration_s"
) -> int:
    """The number of samples of a run of ``duration_s`` at ``Ts``; raise if it cannot be run.

    ``duration_name`` is what the errors call the duration: a Python argument, or the command
    line's ``--duration``.

    Raises
    ------
    ParameterError
        If the run has no sample, more than :data:`MAX_SAMPLES`, or more than
        :data:`MAX_STEPS_PER_SAMPLE` integrator steps of ``step_s`` per sample.
    """
    positive(duration_s, duration_name)
    n = round(duration_s / Ts)
    if n < 1:
        raise ParameterError(
            f"the run ({duration_s:g} s) is shorter than one controller sample "
            f"(controller.Ts_s = {Ts:g} s): lengthen the run or shorten Ts_s"
        )
    if n > MAX_SAMPLES:
        raise ParameterError(
            f"the run ({duration_s:g} s at controller.Ts_s = {Ts:g} s) has {n} samples, more "
            f"than the {MAX_SAMPLES} one run may have: shorten {duration_name}, "
            "simulation.settle_s or the trajectory, or split the study into runs"
        )
    steps = Ts / step_s
    if steps > MAX_STEPS_PER_SAMPLE:
        raise ParameterError(
            f"simulation.integrator_step_s = {step_s:g} s gives {steps:.3g} integrator steps per "
            f"controller sample, more than {MAX_STEPS_PER_SAMPLE}: use a step >= "
            f"{Ts / MAX_STEPS_PER_SAMPLE:g} s"
        )
    return n


def _checked(role: str, obj: object, protocol: type, methods: str) -> None:
    """Raise unless ``obj`` follows the step ``protocol`` of its ``role``."""
    if not Boundary.of(role, obj).follows(protocol)(obj):
        raise ParameterError(
            f"{role} must implement the {protocol.__name__} protocol ({methods}), got "
            f"{type(obj).__name__}"
        )


def _compensation(
    trajectory: Trajectory,
    pred: PredictionModel,
    Ts: float,
    loop: LoopSettings,
    plan: PlannedMotion | None,
) -> BendingCompensation | None:
    """With ``loop.bending_compensation`` or ``loop.elastic_reference = "planned"``, the
    reference informed by the bending predicted along the plan (tabulated in ``plan``)."""
    if not _bent_reference(loop):
        return None
    return BendingCompensation(
        pred.model, trajectory, Ts, loop.penalised_outputs, loop.elastic_output_unit_m,
        0.0 if loop.outputs == "end_effector" else loop.bending_compensation,
        loop.elastic_reference == "planned", plan,
    )  # fmt: skip


def _lookahead(
    trajectory: Trajectory,
    pred: PredictionModel,
    horizon: int,
    Ts: float,
    compensation: BendingCompensation | None,
) -> ReferenceLookahead:
    """The controller's reference over its ``horizon`` at ``Ts``, one column per controlled
    output of ``pred``: the planned joint angles and zero, or the rows of ``compensation``."""
    return ReferenceLookahead(trajectory, horizon, Ts, pred.C_z.shape[0],
                              rows=compensation.rows if compensation else None)  # fmt: skip


def _bent_reference(loop: LoopSettings) -> bool:
    """Whether the controller's reference holds the bending predicted along the plan."""
    return bool(loop.bending_compensation) or loop.elastic_reference == "planned"


def run_closed_loop(
    plant: ERLSModel,
    prediction: ERLSModel,
    trajectory: Trajectory,
    controller: Controller,
    estimator: Estimator,
    sensor_settings: SensorSettings | None = None,
    loop: LoopSettings | None = None,
    duration_s: float | None = None,
    progress=None,
    stop: Callable[[], bool] | None = None,
    conditions: PlantConditions | None = None,
    seed: int = 0,
) -> ClosedLoopResult:
    """Run the paper's control scheme (Fig. 2) on ``plant`` and return everything recorded.

    Parameters
    ----------
    plant, prediction
        The true plant and the controller's (and estimator's) model: they may differ (mesh,
        parameters).
    trajectory
        The planned joint motion; its start is the initial configuration, at rest and undeformed.
    controller
        Any :class:`~flexlink.control.Controller` (its step protocol: :mod:`flexlink.control.
        protocol`), built for the loop's sample time ``loop.Ts_s`` and motor limits (e.g. by
        :meth:`flexlink.experiments.Experiment.make_controller`).
    estimator
        Any :class:`~flexlink.estimation.Estimator` (:mod:`flexlink.estimation.protocol`), e.g.
        :meth:`flexlink.experiments.Experiment.make_estimator`.
    sensor_settings, loop
        Sensors and noise, the loop's sample time, motor limits and timing (defaults when
        omitted).
    duration_s
        Simulated time; default: the trajectory plus ``loop.settle_s``.
    progress
        Optional callable ``progress(t, t_end)`` called every 50 samples.
    conditions
        What the plant meets that the controller is not told: torque-constant error,
        disturbance torque, initial offset (default: none).
    stop
        Optional callable polled before every sample; when it returns true the run ends there,
        incomplete, with the message ``"interrupted at t = …"`` (a signal handler's request).
    seed
        Seed of the sensors' noise and dropouts.

    Raises
    ------
    ParameterError
        If the run would have no sample, more than :data:`MAX_SAMPLES` samples, or more than
        :data:`MAX_STEPS_PER_SAMPLE` integrator steps per sample, or if ``controller`` or
        ``estimator`` does not follow its protocol.
    UserCodeError
        If a user-supplied ``controller`` or ``estimator`` raises, or returns what its protocol
        does not allow (a torque that is not ``n_q`` finite numbers, an estimate that is not
        finite, a horizon that is not an integer from 1 to
        :data:`~flexlink.simulation.user_code.MAX_HORIZON`).
    """
    _checked("controller", controller, Controller, "horizon, reset(x0, w0), step(x_hat, reference)")
    _checked("estimator", estimator, Estimator, "reset(x0), update(y), predict(w)")
    sensor_settings = sensor_settings or SensorSettings()
    loop = loop or LoopSettings()
    conditions = conditions or PlantConditions()
    conditions.check_motors(plant.n_q)
    if loop.perfect_state and plant.n_x != prediction.n_x:
        raise ParameterError(
            "loop.perfect_state needs the plant and the prediction model to have the same "
            f"state size, got {plant.n_x} and {prediction.n_x}"
        )
    Ts = loop.Ts_s
    t_end = trajectory.duration_s + loop.settle_s if duration_s is None else duration_s
    n_steps = check_run_size(t_end, Ts, loop.integrator_step_s)
    sensors = Sensors(plant, sensor_settings, seed)
    pred = PredictionModel(
        prediction, Ts, sensor_settings.gauges, loop.penalised_outputs,
        elastic_unit_m=loop.elastic_output_unit_m,
        end_effector_outputs=loop.outputs == "end_effector", input_substeps=loop.input_substeps,
    )  # fmt: skip
    sim = PlantSimulator(
        plant, loop.integrator_step_s, method=loop.method,
        rtol=loop.rtol, atol=loop.atol,
    )  # fmt: skip
    diverged = DivergenceCheck(
        plant, loop.max_elastic_m, loop.max_elastic_rad, "simulation.max_elastic_m",
        "simulation.max_elastic_rad",
    )  # fmt: skip
    q0 = trajectory.sample(0.0).q
    x_true = plant.state(conditions.initial_q(q0))
    x0_hat = prediction.state(q0)
    w = np.zeros(plant.n_q)
    pred.linearize(x0_hat, w)
    est = Boundary.of("estimator", estimator)
    est.call("reset", estimator.reset, x0_hat.copy())
    estimator_model_based = est.follows(ModelBasedEstimator)(estimator)
    n_y = len(sensors.names)
    ctrl = Boundary.of("controller", controller)
    horizon = ctrl.horizon(controller)
    ctrl.call("reset", controller.reset, x0_hat.copy(), w.copy())
    model_based = ctrl.follows(ModelBasedController)(controller)
    signals = ("t", "x_true", "x_hat", "y", "innovation", "tau", "qp_status", "qp_iterations",
               "step_time_s", "nis", "trace_p")  # fmt: skip
    rec: dict[str, list] = {k: [] for k in signals}
    completed, message = True, ""
    n_sub = loop.input_substeps
    plan = (  # the plan tabulated with the controller's model, for what needs it
        PlannedMotion(prediction, trajectory, Ts)
        if _bent_reference(loop) or loop.inertia_adaptation_s else None
    )  # fmt: skip
    compensation = _compensation(trajectory, pred, Ts, loop, plan)
    adaptation = (  # fitted against the torque of the reference the cranks are given
        InertiaAdaptation(plan.flexible_torque() + compensation.shift_torque()
                          if compensation else plan.flexible_torque(),
                          Ts, loop.inertia_adaptation_s)
        if plan is not None and loop.inertia_adaptation_s else None
    )  # fmt: skip
    torque_bounds = loop.torque_bounds
    inertia_rec: list[np.ndarray] = []
    w_computed = w.reshape(1, -1).copy()
    w_model = w.copy()  # the model's mean torque over the last interval: x(t_k) its result

    def relinearize(
        x_lin: np.ndarray, w_lin: np.ndarray, t_lin: float
    ) -> tuple[Linearization, object]:
        try:
            lin = pred.compute(x_lin, w_lin)
            if not model_based:
                return lin, None
            return lin, ctrl.call("prepare_model", controller.prepare_model, lin, t=t_lin)
        except UserCodeError:
            raise
        except (FlexlinkError, ValueError, np.linalg.LinAlgError) as exc:
            # an estimate gone far off gives a model no controller can use: the loop is lost
            raise SimulationError(f"no usable prediction model at the estimate ({exc})") from None

    def relinearize_due(j: int) -> bool:
        return bool(loop.relinearize_every) and j > 0 and j % loop.relinearize_every == 0

    pending, pending_due = None, -1
    background = loop.background and loop.model_latency_steps > 0
    executor = ThreadPoolExecutor(max_workers=1) if background else None
    parts = np.zeros((n_steps, len(STEP_PARTS) + 1))
    sample_parts = np.zeros((n_steps, len(SAMPLE_PARTS)))
    n_whole = 0  # samples run to their end
    lookahead = _lookahead(trajectory, pred, horizon, Ts, compensation)
    lookahead.prefetch(0)  # the first chunk too is evaluated before a step needs it
    wall0 = time.perf_counter()
    with threadpool_limits(limits=1, user_api="blas"), executor or nullcontext():
        for k in range(n_steps):
            t_sample = time.perf_counter()
            if background and pending is not None:  # the worker's slack ends with the sample
                wait_for((pending,))
            _wait_for_sample_instant()
            t = k * Ts
            if stop is not None and stop():
                completed, message = False, f"interrupted at t = {t:.4g} s"
                break
            t_measure = time.perf_counter()
            y = sensors.measure(x_true, t)
            t0 = time.perf_counter()
            try:
                upd = estimator.update(y)
            except (Exception, SystemExit) as exc:
                if not est.user:
                    raise
                raise est.failed("update", exc, t) from exc
            if est.user:
                upd = est.estimate(upd, t, prediction.n_x, n_y)
            else:
                upd = EstimateRecord.of(upd, n_y)
            x_hat = x_true.copy() if loop.perfect_state else upd.x
            t1 = time.perf_counter()
            try:
                if loop.model_latency_steps == 0 and relinearize_due(k):  # on the path
                    pending, pending_due = relinearize(x_hat, w_model, t), k
                if pending is not None and k == pending_due:  # the model linearised earlier
                    lin, prepared = pending.result() if background else pending
                    pred.apply(lin)
                    if estimator_model_based:
                        est.call("set_model", estimator.set_model, lin, t=t)
                    if model_based:
                        ctrl.call("set_prepared", controller.set_prepared, prepared, t=t)
                    pending = None
            except SimulationError as exc:
                completed, message = False, f"stopped at t = {t:.4g} s: {exc}"
                break
            t2 = time.perf_counter()
            ref = lookahead.at(k)
            t3 = time.perf_counter()
            try:
                out = controller.step(x_hat, ref)
            except (Exception, SystemExit) as exc:
                if not ctrl.user:
                    raise
                raise ctrl.failed("step", exc, t) from exc
            if ctrl.user:  # the torques of the sample's equal sub-intervals, a checked copy
                w, info = ctrl.torque(out, t, plant.n_q, n_sub)
            else:
                w, info = out
                w = np.array(w, dtype=float)  # a copy: the controller may reuse it
                rows = w.shape[0] if w.ndim == 2 else 1
                if (
                    w.size != rows * plant.n_q
                    or rows not in (1, n_sub)
                    or not np.all(np.isfinite(w))
                ):
                    completed = False
                    message = (
                        f"stopped at t = {t:.4g} s: the controller returned {w.tolist()}, "
                        f"not {plant.n_q} finite torques"
                        + (f" (or {n_sub} rows of them, one per sub-interval)" if n_sub > 1 else "")
                    )
                    break
                w = w.reshape(rows, plant.n_q)
                info = StepRecord.of(info)
            t4 = time.perf_counter()
            job = None
            if loop.model_latency_steps > 0 and relinearize_due(k + 1):
                job = (relinearize, x_hat.copy(), w_model.copy(), t)
                pending_due = k + loop.model_latency_steps
                if not background:  # on the loop's thread, before the torque goes out
                    try:
                        pending, job = job[0](*job[1:]), None
                    except SimulationError as exc:
                        completed, message = False, f"stopped at t = {t:.4g} s: {exc}"
                        break
            step_time = time.perf_counter() - t0
            parts[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3 - info.solve_time_s,
                        info.solve_time_s, t0 + step_time - t4, info.solver_time_s)  # fmt: skip
            if job is not None:  # the torque is out: start the worker
                pending = executor.submit(*job)
            lookahead.prefetch(k + 1)  # and evaluate the next chunk of the reference if due
            # with a one-sample computation delay the torque computed now is applied next sample
            w_next = w if loop.delay_steps == 0 else w_computed
            w_computed = w
            w_model = w_next.mean(axis=0)  # the mean torque: its impulse over the sample
            w_motors = w_next  # with the inertia adaptation, the torque the rig needs beyond
            if adaptation is not None:  # the model's (the estimator is told w_next)
                w_motors = np.clip(w_next + adaptation.correction(k, len(w_next)), *torque_bounds)
                inertia_rec.append(adaptation.theta.copy())
            w_applied = w_motors.mean(axis=0)
            values = (t, x_true, x_hat, y, upd.innovation, w_applied, info.status,
                      info.iterations, step_time, upd.nis, upd.trace_P)  # fmt: skip
            for key, value in zip(signals, values, strict=True):
                rec[key].append(value)
            h_sub = Ts / w_next.shape[0]
            plant_start = time.perf_counter()
            for j, w_held in enumerate(w_motors):
                w_plant = conditions.applied_torque(w_held, t + j * h_sub)
                x_true, _, _ = sim.advance(x_true, w_plant, h_sub)
            plant_s = time.perf_counter() - plant_start
            if adaptation is not None:
                adaptation.update(k, w_applied)
            reason = diverged(x_true)
            if reason is not None:
                completed, message = False, f"diverged at t = {t + Ts:.4g} s: {reason}"
                break
            t_predict = time.perf_counter()
            try:  # for the next sample: off the measurement-to-torque path
                estimator.predict(w_next if w_next.shape[0] > 1 else w_next[0])
            except SimulationError as exc:
                completed, message = False, f"stopped at t = {t + Ts:.4g} s: {exc}"
                break
            except (Exception, SystemExit) as exc:
                if not est.user:
                    raise
                raise est.failed("predict", exc, t) from exc
            t_done = time.perf_counter()
            timed = (t0 - t_measure, step_time, plant_s, t_done - t_predict)
            sample_parts[k] = (*timed, t_done - t_sample - sum(timed))
            n_whole = k + 1
            if progress is not None and k % 50 == 0:
                progress(t, t_end)
    if progress is not None and completed:  # the bar's exact end, short runs included
        progress(t_end, t_end)
    wall = time.perf_counter() - wall0
    t_rec = np.array(rec["t"], dtype=float)
    planned = trajectory.sample(t_rec)  # the plan at every sample
    q_ref, qd_ref = compensation.cranks(t_rec) if compensation else (planned.q, planned.qd)
    return ClosedLoopResult(
        **{k: np.array(v) for k, v in rec.items()},
        q_ref=np.reshape(q_ref, (-1, plant.n_q)),
        qd_ref=np.reshape(qd_ref, (-1, plant.n_q)),
        q_plan=planned.q.reshape(-1, plant.n_q),
        y_names=sensors.names,
        z_names=tuple(f"q{j + 1}" for j in range(plant.n_q)) + tuple(loop.penalised_outputs),
        qp_failures=ctrl.count(controller, "failures"),
        completed=completed,
        message=message,
        trajectory_duration_s=float(trajectory.duration_s),
        wall_time_s=wall,
        step_parts_s=dict(
            zip((*STEP_PARTS, "qp_solver"), parts[: len(rec["t"])].T.copy(), strict=True)
        ),
        sample_parts_s=dict(zip(SAMPLE_PARTS, sample_parts[:n_whole].T.copy(), strict=True)),
        inertia_error=np.array(inertia_rec).reshape(len(inertia_rec), plant.n_q),
        metadata={"controller": {"kind": ctrl.name, "horizon": horizon}},
    )
