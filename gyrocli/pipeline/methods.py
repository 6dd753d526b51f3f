"""Run a direct-angle control method (``controller.kind``) through the paper's chunk loop.

``whole_angle`` and ``energy_mode_tuning`` step their own kernel (``kernel/_methods.pyx``)
behind the chunk loop's kernel interface (``MethodKernel``): a start-up calibration, open loop,
then their loops, which ``CalibrationHandover`` closes between two chunks. Everything after the
kernel is the paper's run's (``chunks.drive``, ``simulate.gather`` and the consumers of
``consumers`` and ``traces``): the angle readout (eq. 11, here on the measured position and
velocity at the calibrated carrier), the angle-error window metrics, the zero-phase reference,
the Allan series, the traces, the divergence status. Two consumers score what only these
methods have: the loops' errors (``LoopErrors``) and the errors of what they hold of the plant
(``HeldParameterErrors``). ``ideal`` is the paper's run with the true parameters in the
controller and an observer that starts from them: the floor. The laws are in docs/methods.md.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..analysis.metrics import POWER, WindowStats, finite_or_none
from ..kernel import _methods
from ..kernel import methods_inputs as M
from ..scenario import PARAMETERS, Scenario
from .chunks import (
    Chunk,
    ChunkBuffers,
    Consumer,
    Kernel,
    Part,
    RunContext,
    RunEnd,
    chunk_signals,
    drive,
    new_trace,
)
from .consumers import AllanErrors, AngleErrors, AngleReadout, ZeroPhaseReference, _relative
from .method_calibration import calibrate
from .signals import draw_noise, exogenous, noise_stream
from .simulate import KIND_RUNNERS, STATUS_TEXT, RunResult, gather, run
from .traces import TraceWriter

# The direct methods' kernel shares the paper's status codes and adds one (methods.h).
STATUS_TEXT[M.STATUS_LOST] = "diverged"
REASON = {
    M.STATUS_NONFINITE: "non-finite state",
    M.STATUS_RUNAWAY: "runaway",
    M.STATUS_LOST: "amplitude lost",
}
LOOPS_HELD = 0.05  # RMS of E2 / E0 - 1 and of Q / E0 over the angle window below which the loops hold


def ideal_scenario(sc: Scenario) -> Scenario:
    """The paper's method with perfect knowledge: the controller cancels the true parameters and
    the observer starts from them (and keeps adapting: with the parameters frozen and only the
    rate adapting, the paper's case gave a worse floor, 0.25 against 0.17 deg on seed 1, the
    parameter rows absorbing part of the rate-tracking error)."""
    out = sc.model_copy(deep=True)
    out.controller.kind = "adaptive"
    out.controller.use_true_parameters = True
    out.observer.initial_error = 0.0
    return out


def run_ideal(
    sc: Scenario,
    progress: Callable[[float], None] | None = None,
    seed: int | np.random.SeedSequence | None = None,
) -> RunResult:
    """The floor: the paper's run on perfect knowledge (its observer's estimates are reported,
    though the controller does not use them)."""
    result = run(ideal_scenario(sc), progress, seed)
    result.scenario = sc
    result.metrics["method"] = "ideal"
    return result


def position_stream(seed: int | np.random.SeedSequence) -> np.random.Generator:
    """The position channel's noise: a stream of its own, so the velocity noise of a seed is the
    same whichever channels a method reads."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    return np.random.default_rng(np.random.SeedSequence(ss.entropy, spawn_key=(*ss.spawn_key, 2**31)))


class ReadingNoise:
    """Position and velocity readings' noise, (n, 4): x, y, vx, vy."""

    def __init__(self, sc: Scenario, seed) -> None:
        fs = sc.simulation.sample_rate
        self.velocity = noise_stream(seed)
        self.position = position_stream(seed)
        self.sv = sc.noise.per_sample(fs)
        self.sp = sc.noise.per_sample(fs, sc.noise.position_sigma)

    def draw(self, n: int) -> np.ndarray:
        out = np.empty((n, 4))
        out[:, 2:4] = draw_noise(self.velocity, self.sv, n)
        out[:, 0:2] = draw_noise(self.position, self.sp, n)
        return out


@dataclass
class MethodChunk(Chunk):
    """A chunk of a direct method's run. Its trace rows are ``methods_inputs.TRACE_COLUMNS``;
    the method has no observer, so its estimate of the state is what it reads (the angle is read
    from the readings) and it has no rate estimate."""

    known: M.Knowledge | None = None  # what the loops held of the plant (None: calibrating)

    @property
    def columns(self) -> tuple[str, ...]:
        return M.TRACE_COLUMNS

    def signal(self, name: str) -> np.ndarray:
        return self.trace[M.COLUMN[name]]

    @property
    def plant(self) -> np.ndarray:
        return self.trace[M.PLANT_ROWS]

    @property
    def estimate(self) -> np.ndarray:
        """The readings zx_pos, zy_pos, zx, zy."""
        return self.trace[M.READING_ROWS]

    @property
    def omega_estimate(self) -> None:
        return None


def _needs_calibration(sc: Scenario) -> bool:
    c = sc.controller
    if c.kind == "whole_angle":
        return "calibrated" in (c.whole_angle.stiffness_trim, c.whole_angle.damping_compensation)
    return c.energy_mode_tuning.knowledge == "calibrated"


class MethodKernel(Kernel):
    """``_methods.simulate`` behind the chunk loop's kernel interface: ``advance(k0, n)`` returns
    a :class:`MethodChunk`. It keeps the true plant's bookkeeping of :class:`chunks.Kernel`
    (``true_parameters``) and replaces the paper's inputs and stepping: four readings with the
    position channel's noise of its own, and what the method knows of the plant (``known``,
    the true plant until the calibration hands its result over through ``close_loops``)."""

    def __init__(self, sc: Scenario, seed: int | np.random.SeedSequence | None) -> None:
        self.sc = sc
        self.noise = ReadingNoise(sc, sc.seed if seed is None else seed)
        self.state = M.initial_state(sc)
        self.gamma = np.zeros(0)  # no adaptation gain: the loops' states are in the state
        self.truth_angle = 0.0
        self.seconds = 0.0
        self.known = M.Knowledge.of_plant(self.true_parameters(0))
        self.loops_on = False
        self.carrier = 2 * math.pi * sc.controller.w0_hz  # eq. 11's carrier until the loops close
        if not _needs_calibration(sc):
            self.close_loops(self.known)

    def close_loops(self, known: M.Knowledge) -> None:
        """From the next chunk on, the loops act on ``known`` and the angle is read at its carrier."""
        self.known, self.loops_on, self.carrier = known, True, known.carrier
        M.start_trim(self.state, known)

    def advance(self, k0: int, n: int, buffers: ChunkBuffers | None = None) -> MethodChunk:
        sc, sub = self.sc, self.sc.simulation.substeps
        dt = 1.0 / sc.simulation.sample_rate
        true_phys = self.true_parameters(k0)
        plant = M.plant_record(sc, true_phys)
        params = M.method_params(sc, self.known, self.loops_on)
        signals = chunk_signals(sc, k0, n)
        trace = new_trace(buffers, 1, n, M.NT)[0]  # trace.T has each signal contiguous
        noise = self.noise.draw(n)
        status, done, secs = _methods.simulate(plant, params, signals.exo, noise, self.state, trace)
        self.seconds += secs
        omega_true, truth, self.truth_angle = signals.truth(done, sub, dt, self.truth_angle)
        return MethodChunk(
            k0,
            trace[:done].T,
            true_phys,
            omega_true,
            truth,
            np.zeros(done),  # no virtual carousel
            status,
            None,  # no change detector
            carrier=self.carrier,
            known=self.known if self.loops_on else None,
        )


class CalibrationHandover:
    """The start-up calibration (``direct_angle.calibration_s``): it records the open-loop
    readings and force up to the calibration's end, where it asks a chunk to end, fits the
    stiffness and damping (``method_calibration.calibrate``) and closes the loops on the result."""

    def start(self, context: RunContext) -> None:
        sc = context.scenario
        self.sc, self.kernel, self.dt = sc, context.kernel, context.dt
        calibrating = _needs_calibration(sc)
        self.at = int(round(sc.controller.direct_angle.calibration_s * context.fs)) if calibrating else 0
        self.record: list[np.ndarray] = []
        self.summary: dict = {}
        if self.at:
            context.split_at(self.at)

    def add(self, chunk: Chunk) -> None:
        if chunk.k0 >= self.at:
            return
        self.record.append(np.array(chunk.trace.T))
        if chunk.k0 + chunk.n == self.at and chunk.status == M.STATUS_OK:
            known, self.summary = self._calibrate(np.concatenate(self.record))
            self.kernel.close_loops(known)

    def _calibrate(self, record: np.ndarray) -> tuple[M.Knowledge, dict]:
        col = M.COLUMN
        position = record[:, [col["zx_pos"], col["zy_pos"]]]
        velocity = record[:, [col["zx"], col["zy"]]]
        # The force at each reading's sample and at the next one (beta, the only force applied).
        nxt = exogenous(self.sc, self.at, 1)[0, 1:3]
        force = np.vstack([record[:, [col["ux"], col["uy"]]], nxt])
        sigma = self.sc.noise.per_sample(self.sc.simulation.sample_rate)
        return calibrate(position, velocity, force, self.sc.plant.m, self.dt, sigma)

    @property
    def refined(self) -> bool:
        """The calibration's fit was taken (or none was needed)."""
        return self.summary.get("calibration_refined", True)

    def finish(self, end: RunEnd) -> Part:
        metrics = {**self.summary, "calibration_s": self.at * self.dt}
        metrics["carrier_hz"] = self.kernel.known.carrier / (2 * math.pi)
        return Part(metrics)


class LoopErrors:
    """The loops' errors over ``metrics.angle_window``: E2 / E0 - 1 and Q / E0 (RMS), and
    ``converged``: both within ``LOOPS_HELD`` (the weighted energy control's E2 sits d_bar / g_E
    below E0 by design) and the calibration's fit taken."""

    def __init__(self, calibration: CalibrationHandover) -> None:
        self.calibration = calibration

    def start(self, context: RunContext) -> None:
        self.e0 = context.scenario.plant.orbit.semi_major**2
        self.amplitude = context.window("angle_window", {POWER})
        self.quadrature = context.window("angle_window", {POWER})

    def add(self, chunk: Chunk) -> None:
        self.amplitude.add(chunk.k0, chunk.signal("e2") / self.e0 - 1.0)
        self.quadrature.add(chunk.k0, chunk.signal("q") / self.e0)

    def finish(self, end: RunEnd) -> Part:
        amplitude = finite_or_none(self.amplitude.rms)
        quadrature = finite_or_none(self.quadrature.rms)
        held = (amplitude or math.inf) < LOOPS_HELD and (quadrature or math.inf) < LOOPS_HELD
        converged = end.ok and held and self.calibration.refined
        return Part({"amplitude_error_rms": amplitude, "quadrature_rms": quadrature, "converged": converged})


class HeldParameterErrors:
    """Relative errors, over ``metrics.param_window``, of what the method holds of the plant
    (``param_rel_error``): absent, not zero, for what it does not hold (the mass, the rate)."""

    def start(self, context: RunContext) -> None:
        self.sc, self.context = context.scenario, context
        context.window("param_window")  # refused now if it holds no sample, not mid-run
        self.params: dict[str, WindowStats] = {}

    def held(self, chunk: MethodChunk) -> dict[str, float | np.ndarray]:
        """What the loops held over the chunk, SI."""
        known, m = chunk.known, self.sc.plant.m
        k, d = known.stiffness * m, known.damping * m
        held: dict[str, float | np.ndarray] = {}
        c = self.sc.controller
        if c.kind == "whole_angle":
            if c.whole_angle.stiffness_trim == "calibrated":
                held.update(kxx=k[0, 0], kyy=k[1, 1], kxy=k[0, 1])
            if c.whole_angle.damping_compensation == "calibrated":
                held.update(dxx=d[0, 0], dyy=d[1, 1], dxy=d[0, 1])
            return held
        mean, k1, k2 = 0.5 * (k[0, 0] + k[1, 1]), chunk.signal("k1_hat"), chunk.signal("k2_hat")
        held.update(kxx=mean + m * k1, kyy=mean - m * k1, kxy=m * k2, dxx=d[0, 0], dyy=d[1, 1])
        if c.energy_mode_tuning.cross_damping:
            held["dxy"] = d[0, 1]
        return held

    def add(self, chunk: MethodChunk) -> None:
        if chunk.known is None:  # calibrating: nothing held yet
            return
        for name, value in self.held(chunk).items():
            if name not in self.params:
                self.params[name] = self.context.window("param_window", {POWER})
            error = _relative(np.broadcast_to(value, (chunk.n,)).astype(float), chunk.true_parameters[name])
            self.params[name].add(chunk.k0, error)

    def finish(self, end: RunEnd) -> Part:
        errors = {k: finite_or_none(v.rms) for k, v in self.params.items() if k in PARAMETERS}
        return Part({"param_rel_error": errors})


def method_consumers(sc: Scenario) -> list[Consumer]:
    """The consumers of a direct method's run, in the order each chunk visits them: the
    calibration's hand-over, the readout before what scores it, the paper run's scoring, then
    what only these methods have."""
    calibration, readout, angle = CalibrationHandover(), AngleReadout(), AngleErrors()
    chain = [calibration, readout, angle, ZeroPhaseReference(readout), LoopErrors(calibration)]
    chain.append(HeldParameterErrors())
    if sc.metrics.allan:
        chain.append(AllanErrors())
    if sc.output.traces:
        chain.append(TraceWriter(angle))
    return chain


def run_method(
    sc: Scenario,
    progress: Callable[[float], None] | None = None,
    seed: int | np.random.SeedSequence | None = None,
) -> RunResult:
    """Simulate a whole_angle or energy_mode_tuning scenario end to end (see :func:`simulate.run`)."""
    wall0 = time.perf_counter()
    context = RunContext(sc, MethodKernel(sc, seed))
    consumers = method_consumers(sc)
    end = drive(context, consumers, progress)
    result = gather(context, consumers, end)
    result.final_gamma = None
    result.metrics["method"] = sc.controller.kind
    result.metrics["diverged_reason"] = REASON.get(end.status)
    result.metrics["wall_seconds"] = time.perf_counter() - wall0
    return result


KIND_RUNNERS.update(whole_angle=run_method, energy_mode_tuning=run_method, ideal=run_ideal)
