"""The chunk loop: the kernel stepped chunk by chunk, each chunk handed to a list of consumers.

As scipy's ``solve_ivp`` leaves the stepping to its solvers and only keeps books, this module
only keeps books: it sets up the kernel's inputs (``Kernel``), cuts the run into chunks that end
on every parameter change (``drive``), and hands each chunk, as a record with named fields
(``Chunk``), to the consumers. A consumer is anything with ``start(context)``, ``add(chunk)``
and ``finish(end) -> Part`` (``Consumer``): the angle readout, the window metrics, the
attribution, the Allan series, the trace writer, the start-up fit's hand-over. What a run
reports is the union of their parts; adding a metric is adding a consumer.
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from collections.abc import Set as AbstractSet
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from ..analysis.metrics import EVERYTHING, WindowStats
from ..kernel import _core
from ..kernel import layout as L
from ..kernel.inputs import check_finite, kernel_inputs
from ..scenario import PARAMETERS, Scenario, ScenarioError, plant_at
from .signals import draw_noise, exogenous, noise_stream

# Row of each named signal in a chunk's trace (``layout.TRACE_COLUMNS``).
ROW = {name: i for i, name in enumerate(L.TRACE_COLUMNS)}
PLANT_ROWS = slice(ROW["x"], ROW["vy"] + 1)  # x, y, vx, vy
ESTIMATE_ROWS = slice(ROW["xh"], ROW["vyh"] + 1)  # their estimates
CONTROL_READING_ROWS = slice(ROW["ux"], ROW["zy"] + 1)  # ux, uy, zx, zy
# Where the true plant parameters go in the kernel's parameter vector.
TRUE_PARAMETER_ENTRIES = [L.P_M, L.P_KXX, L.P_KYY, L.P_KXY, L.P_DXX, L.P_DYY, L.P_DXY]
# The fields runs stepped in one kernel call must share (``_core.simulate_batch``,
# ``_core.simulate_ekf_batch``); ``ekf_n``, the EKF's order, is 0 for the Lyapunov observer.
STRUCTURE_FIELDS = (
    "controller_kind",
    "ekf_n",
    "meas_pos",
    "centrifugal",
    "angacc",
    "gain_ls",
    "filtered",
    "aug",
    "use_true",
    "sampled",
    "delay",
    "predict",
    "sinc",
    "sub",
    "dt",
)


def running_integral(carry: float, increments: np.ndarray) -> tuple[np.ndarray, float]:
    """A running sum at the start of each sample, and the carry for the next chunk.

    ``increments[k]`` is what sample k adds over its length; the value at its start is
    ``carry`` plus the increments before it.
    """
    out = np.empty(increments.size)
    out[0] = carry
    np.cumsum(increments[:-1], out=out[1:])
    out[1:] += carry
    return out, float(out[-1] + increments[-1])


def carousel_rates(p: np.ndarray, k0: int, n: int, dt: float) -> np.ndarray:
    """The virtual carousel's rate (rad/s) at the starts of samples k0 .. k0 + n - 1, as the
    kernel has it: constant, then a cosine fade to 0 at its end (docs/kernel.md)."""
    rate, end, fade = p[L.P_CAROUSEL], p[L.P_CAROUSEL_END], p[L.P_CAROUSEL_FADE]
    if rate == 0.0:
        return np.zeros(n)
    t = (k0 + np.arange(n)) * dt
    left = np.clip(end - t, 0.0, None)
    fading = rate * 0.5 * (1.0 - np.cos(np.pi * left / max(fade, 1e-300)))
    return np.where(t >= end, 0.0, np.where(left >= fade, rate, fading))


def sampled_truth(
    exo: np.ndarray, done: int, sub: int, dt: float, carry: float
) -> tuple[np.ndarray, np.ndarray, float]:
    """The true rate at each of ``done`` sample starts, the true angle there (the integral of the
    rate by Simpson's rule over each RK4 sub-step, from ``carry``), and the carry for the next
    chunk: the truth of a kernel's chunk from its ``exo`` array, as ``Kernel.advance`` has it."""
    om = exo[:, 0]
    inc = (om[0:-1:2] + 4 * om[1::2] + om[2::2]) * (dt / sub / 6.0)
    per_sample = inc[: done * sub].reshape(done, sub).sum(axis=1) if sub > 1 else inc[:done]
    truth, carry = running_integral(carry, per_sample[:done])
    return om[: 2 * done * sub : 2 * sub], truth, carry


class ChunkSignals:
    """The exogenous signals of samples k0 .. k0 + n - 1 (the kernel's ``exo``) and the truth
    they give, read-only: shared by every run of the same signals in this process.

    A Monte Carlo over seeds, or a grid over gains, repeats the same rate profile and
    excitation run after run: sampling them at every RK4 half-step and integrating the true
    angle cost more than any consumer of a chunk, so each is done once (``chunk_signals``).
    """

    def __init__(self, exo: np.ndarray) -> None:
        exo.setflags(write=False)
        self.exo = exo
        self._truths: dict[tuple, tuple[np.ndarray, np.ndarray, float]] = {}

    def truth(self, done: int, sub: int, dt: float, carry: float) -> tuple[np.ndarray, np.ndarray, float]:
        """``sampled_truth`` of these signals, computed once for each (done, carry)."""
        key = (done, sub, dt, carry)
        if key not in self._truths:
            omega, truth, end = sampled_truth(self.exo, done, sub, dt, carry)
            omega = np.ascontiguousarray(omega)
            for a in (omega, truth):
                a.setflags(write=False)
            self._truths[key] = (omega, truth, end)
        return self._truths[key]


# How many chunks' signals a process keeps (each ~6.5 MB at 100 k samples): a run's chunks
# and those of another profile interleaved with it in a batch.
SHARED_CHUNKS = 4
_SHARED: OrderedDict[str, ChunkSignals] = OrderedDict()


def chunk_signals(sc: Scenario, k0: int, n: int) -> ChunkSignals:
    """``exogenous(sc, k0, n)`` and its truth, computed once for every run of the same
    signals (rate profile, excitation, sample rate, sub-steps, length) in this process."""
    sim = sc.simulation
    key = repr((sc.rate, sc.excitation, sim.sample_rate, sim.substeps, sim.duration, k0, n))
    signals = _SHARED.pop(key, None)
    if signals is None:
        signals = ChunkSignals(exogenous(sc, k0, n))
    _SHARED[key] = signals  # most recent last
    while len(_SHARED) > SHARED_CHUNKS:
        _SHARED.popitem(last=False)
    return signals


def decimated(k0: int, n: int, every: int) -> slice:
    """The samples of a chunk (k0 .. k0 + n - 1) that are every ``every``-th of the run,
    wherever the chunk starts."""
    return slice((-k0) % every, n, every)


@dataclass
class Chunk:
    """Samples ``k0 .. k0 + n - 1`` of a run: what the kernel did, and the truth meanwhile.

    ``trace`` has one signal per row (``layout.TRACE_COLUMNS``), each row contiguous; the
    named properties are views of it. ``commanded`` and ``readout`` are filled in by the
    carousel's bookkeeping and the angle readout, which come before the consumers that use them.
    """

    k0: int
    trace: np.ndarray
    true_parameters: dict[str, float]  # constant over a chunk: chunks end on every change
    omega_true: np.ndarray  # the true rate at each sample start (rad/s)
    truth: np.ndarray  # the true angle at each sample start: the integral of the rate (rad)
    turning: np.ndarray  # the virtual carousel's rate at each sample (rad/s)
    status: int
    reset_at: float | None  # the kernel's last reset of the gain in this chunk (s), if any
    # Filled in by the consumers that come first, for those after them:
    commanded: np.ndarray | None = None  # the carousel's commanded turn so far (rad; None: never ran)
    readout: Readout | None = None  # the sensor's angles
    # The carrier eq. 11 reads the angle at (rad/s); None: controller.w0_hz. The direct-angle
    # methods read it at the carrier their calibration found.
    carrier: float | None = None

    @property
    def n(self) -> int:
        return self.trace.shape[1]

    @property
    def columns(self) -> tuple[str, ...]:
        """The names of the trace's rows."""
        return L.TRACE_COLUMNS

    def signal(self, name: str) -> np.ndarray:
        return self.trace[ROW[name]]

    @property
    def plant(self) -> np.ndarray:
        """x, y, vx, vy (m, m/s)."""
        return self.trace[PLANT_ROWS]

    @property
    def estimate(self) -> np.ndarray:
        """The observer's xh, yh, vxh, vyh."""
        return self.trace[ESTIMATE_ROWS]

    @property
    def omega_estimate(self) -> np.ndarray | None:
        """The estimated rate (rad/s); None for a kernel that estimates none."""
        return self.trace[ROW["th_omega"]]

    @property
    def mass_estimate(self) -> np.ndarray:
        return 1.0 / self.trace[ROW["th_inv_m"]]


@dataclass
class Readout:
    """The sensor's angles over a chunk (rad), from ``consumers.AngleReadout``."""

    phi: np.ndarray  # eq. 11 on the estimates, unwrapped, the carousel's commanded turn added back
    measured: np.ndarray  # -LPF(phi): the measured rotation
    delay: int  # the lag compensation (samples): sample k is scored against the truth at k - delay
    first: int  # the first sample with a truth ``delay`` samples earlier
    earlier: np.ndarray  # those truths, for samples ``first`` on (the lag compensation)
    rate_angle: np.ndarray | None  # the integral of the estimated rate (a rate gyro's angle), if any


@dataclass
class Part:
    """A consumer's share of the result."""

    metrics: dict = field(default_factory=dict)
    traces: dict[str, np.ndarray] = field(default_factory=dict)
    extras: dict = field(default_factory=dict)


@dataclass
class RunEnd:
    """How the loop ended."""

    status: int
    steps: int  # samples done
    kernel_seconds: float

    @property
    def ok(self) -> bool:
        return self.status == L.STATUS_OK


class ChunkBuffers:
    """Where the kernel calls of a run (or of a batch) find their noise and write their trace:
    arrays reused chunk after chunk.

    A chunk's trace is 16 MB a run at 100 k samples, its noise 1.6 MB; written into fresh
    memory every chunk (eight runs of a batch: 140 MB, beyond what malloc recycles), they
    cost the page faults of the new pages on top of the work. The chunk loop hands each chunk
    to its consumers before the next is drawn and stepped, and a consumer copies what it
    keeps (``Consumer.add``), so one set of buffers serves the whole run, and the next run on
    the thread (``reused_buffers``). Without them (``Kernel.advance(k0, n)`` called directly)
    every chunk gets new arrays.
    """

    def __init__(self) -> None:
        self._arrays: dict[str, np.ndarray] = {}

    @property
    def nbytes(self) -> int:
        return sum(a.nbytes for a in self._arrays.values())

    def take(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A C-ordered array of ``shape``: the same memory every call for ``name``."""
        size = math.prod(shape)
        flat = self._arrays.get(name)
        if flat is None or flat.size < size:
            flat = self._arrays[name] = np.empty(size)
        return flat[:size].reshape(shape)


_SPARE = threading.local()  # this thread's ChunkBuffers not in use (``reused_buffers``)
KEEP_AT_MOST = 256 * 2**20  # bytes of buffers a thread keeps between runs


@contextmanager
def reused_buffers() -> Iterator[ChunkBuffers]:
    """This thread's buffers for the chunk loop, kept from one run (or batch) to the next.

    A batch of eight runs writes ~150 MB of trace and noise a chunk; on fresh memory every
    batch, the kernel pays for the new pages (it zeroes each on first write: 3.6 % of a
    sweep's profile, 1.9 % with the buffers kept), so a worker keeps them. A loop started
    inside another on this thread (a consumer that simulates) gets buffers of its own. A
    thread keeps one set, of at most ``KEEP_AT_MOST`` bytes (long chunks of large batches are
    let go), until it ends.
    """
    spare = _SPARE.__dict__.setdefault("buffers", [])
    buffers = spare.pop() if spare else ChunkBuffers()
    try:
        yield buffers
    finally:
        if not spare and buffers.nbytes <= KEEP_AT_MOST:
            spare.append(buffers)


def new_trace(buffers: ChunkBuffers | None, count: int, n: int, columns: int) -> np.ndarray:
    """The (count, n, columns) array a kernel call writes its trace into, each run's [b].T
    with its signals' rows contiguous: from ``buffers``, or new."""
    return (buffers or ChunkBuffers()).take("trace", (count, columns, n)).transpose(0, 2, 1)


def new_noise(buffers: ChunkBuffers | None, count: int, n: int) -> np.ndarray:
    """The (count, n, 2) array the runs' measurement noise is drawn into: from ``buffers``, or new."""
    return (buffers or ChunkBuffers()).take("noise", (count, n, 2))


class Kernel:
    """The kernel's inputs and carried state for one run, stepped a chunk at a time.

    ``p``, ``state`` and ``gamma`` are public: the start-up fit hands its result to the
    observer through them, between two chunks.
    """

    def __init__(self, sc: Scenario, seed: int | np.random.SeedSequence | None) -> None:
        # An overflow is refused below by name, not as numpy warnings on stderr.
        with np.errstate(over="ignore", invalid="ignore"):
            if sc.observer.kind == "ekf":
                from ..kernel.ekf_inputs import ekf_kernel_inputs

                # Same state layout for what the controller reads; "gamma" is the EKF's covariance.
                self.p, self.state, self.gamma = ekf_kernel_inputs(sc)
                self._step, self._batch_step = _core.simulate_ekf, _core.simulate_ekf_batch
            else:
                self.p, self.state, self.gamma = kernel_inputs(sc)
                self._step, self._batch_step = _core.simulate, _core.simulate_batch
        check_finite(self.p, self.state, self.gamma)
        self.sc = sc
        self.rng = noise_stream(sc.seed if seed is None else seed)
        self.truth_angle = 0.0  # the integral of the true rate so far (rad)
        self.seconds = 0.0

    def true_parameters(self, k0: int) -> dict[str, float]:
        """The true plant from sample k0 to the chunk's end: the events that have happened by
        k0, the drifts as of their last update (``plant.drift_update_s``), wherever the chunk
        starts, so that how a run is cut into chunks does not move them."""
        plant, dt = self.sc.plant, 1.0 / self.sc.simulation.sample_rate
        true = plant_at(plant.base(), plant.events, [], k0 * dt)
        if plant.drift:
            start, step = _drift_updates(self.sc)
            updated = k0 if k0 < start else start + (k0 - start) // step * step
            true = plant_at(true, [], plant.drift, updated * dt)
        return true

    def structure(self) -> tuple:
        """What runs stepped in one kernel call share (``_core.simulate_batch``,
        ``_core.simulate_ekf_batch``): the observer, the flags, the sample period and the
        sub-steps."""
        return tuple(self.p[name].item() for name in STRUCTURE_FIELDS)

    def advance(self, k0: int, n: int, buffers: ChunkBuffers | None = None) -> Chunk:
        """Step samples k0 .. k0 + n - 1 (fewer if the run stops) and return them as a chunk
        (its noise and trace in ``buffers``, overwritten by the next call, if given)."""
        ahead = self._ahead(k0, n, chunk_signals(self.sc, k0, n), new_noise(buffers, 1, n)[0])
        trace = new_trace(buffers, 1, n, L.NT)[0]  # trace.T has each signal contiguous
        exo = ahead.signals.exo
        status, done, secs = self._step(self.p, exo, ahead.noise, self.state, self.gamma, trace, 1)
        self.seconds += secs
        return self._chunk(ahead, status, done, trace)

    def _ahead(self, k0: int, n: int, signals: ChunkSignals, noise: np.ndarray) -> _Ahead:
        """The true plant put into the record, and the inputs drawn (the noise into ``noise``,
        (n, 2)), for samples k0 .. k0 + n - 1."""
        true_phys = self.true_parameters(k0)
        self.p[TRUE_PARAMETER_ENTRIES] = tuple(true_phys[k] for k in PARAMETERS)  # fields of a record
        draw_noise(self.rng, self.sc.noise.per_sample(self.sc.simulation.sample_rate), n, out=noise)
        # The carousel's rate as the kernel will apply it (the start-up fit may re-program it
        # for the next chunks, to park the orbit).
        turning = carousel_rates(self.p, k0, n, 1.0 / self.sc.simulation.sample_rate)
        return _Ahead(k0, true_phys, signals, noise, turning, float(self.state[L.S_NRESET]))

    def _chunk(self, ahead: _Ahead, status: int, done: int, trace: np.ndarray) -> Chunk:
        """The chunk of what the kernel did with ``ahead`` (``trace``: samples x signals)."""
        dt, sub = 1.0 / self.sc.simulation.sample_rate, self.sc.simulation.substeps
        # The kernel keeps only the last reset of the chunk.
        resets = self.state[L.S_NRESET] > ahead.resets_before
        reset_at = float(self.state[L.S_TRESET]) if resets else None
        omega, truth, self.truth_angle = ahead.signals.truth(done, sub, dt, self.truth_angle)
        return Chunk(
            ahead.k0,
            trace[:done].T,
            ahead.true_phys,
            omega,
            truth,
            ahead.turning[:done],
            status,
            reset_at,
        )


@dataclass
class _Ahead:
    """What a kernel call of one run needs besides its state, drawn before the call."""

    k0: int
    true_phys: dict[str, float]
    signals: ChunkSignals
    noise: np.ndarray
    turning: np.ndarray
    resets_before: float


def advance_together(
    kernels: Sequence[Kernel], k0: int, n: int, buffers: ChunkBuffers | None = None
) -> list[Chunk]:
    """Step samples k0 .. k0 + n - 1 of several runs of one structure in one kernel call
    (``_core.simulate_batch``, or ``_core.simulate_ekf_batch`` for the EKF observer), each as
    ``Kernel.advance`` would alone, bit for bit (their noise and traces in ``buffers``, if given).

    Runs of the same rate profile and excitation share one ``exo`` array (``chunk_signals``).
    One run is advanced on its own.
    """
    if len(kernels) == 1:
        return [kernels[0].advance(k0, n, buffers)]
    count = len(kernels)
    noise = new_noise(buffers, count, n)
    ahead = [k._ahead(k0, n, chunk_signals(k.sc, k0, n), noise[b]) for b, k in enumerate(kernels)]
    p = np.empty(count, dtype=L.PARAMS_DTYPE)
    for b, k in enumerate(kernels):
        p[b] = k.p
    first = ahead[0].signals.exo
    if all(a.signals.exo is first for a in ahead):
        exo = np.broadcast_to(first, (count, *first.shape))
    else:
        exo = np.stack([a.signals.exo for a in ahead])
    state = np.stack([k.state for k in kernels])
    gamma = np.stack([k.gamma for k in kernels])
    trace = new_trace(buffers, count, n, L.NT)
    status, done, secs = kernels[0]._batch_step(p, exo, noise, state, gamma, trace, 1)
    chunks = []
    for b, k in enumerate(kernels):
        k.state[:] = state[b]  # in place: consumers hold the kernel's arrays
        k.gamma[:] = gamma[b]
        k.seconds += secs / count
        chunks.append(k._chunk(ahead[b], int(status[b]), int(done[b]), trace[b]))
    return chunks


class RunContext:
    """What every consumer may read at its start: the scenario, the run's length, the kernel."""

    def __init__(self, sc: Scenario, kernel: Kernel) -> None:
        self.scenario = sc
        self.kernel = kernel
        self.fs = sc.simulation.sample_rate
        self.dt = 1.0 / self.fs
        self.n_total = int(round(sc.simulation.duration * self.fs))
        if self.n_total < 1:
            raise ScenarioError(
                f"simulation.duration: {sc.simulation.duration:g} s is shorter than one sample "
                f"(simulation.sample_rate: {self.fs:g} Hz)"
            )
        self.breaks = set(_parameter_changes(sc, self.n_total))

    def window(self, key: str, keep: AbstractSet[str] = EVERYTHING) -> WindowStats:
        """Statistics over the metrics window ``metrics.<key>``, which must hold a sample of the
        run, accumulating what ``keep`` says (``WindowStats``)."""
        t0, t1 = getattr(self.scenario.metrics, key)
        stats = WindowStats(t0, t1, self.fs, keep)
        if max(stats.i0, 0) > min(stats.i1, self.n_total - 1):
            raise ScenarioError(
                f"metrics.{key}: [{t0:g}, {t1:g}] s holds no sample of the run "
                f"(simulation.duration: {self.scenario.simulation.duration:g} s)"
            )
        return stats

    def split_at(self, k: int) -> None:
        """Let a chunk end at sample k (a consumer that acts between two samples asks this)."""
        self.breaks.add(k)


def _parameter_changes(sc: Scenario, n_total: int) -> list[int]:
    """Sample indices where a true parameter changes (events, drift updates)."""
    fs = sc.simulation.sample_rate
    points = {int(round(ev.time_s * fs)) for ev in sc.plant.events}
    if sc.plant.drift:
        start, step = _drift_updates(sc)
        points.update(range(start, n_total, step))
    return [k for k in points if 0 < k < n_total]


def _drift_updates(sc: Scenario) -> tuple[int, int]:
    """The samples where the drifts are updated: the first drift's start, then every step."""
    fs = sc.simulation.sample_rate
    step = max(1, int(round(sc.plant.drift_update_s * fs)))
    return min(int(round(d.start_s * fs)) for d in sc.plant.drift), step


class Consumer(Protocol):
    """One job of a run, fed its chunks in order."""

    def start(self, context: RunContext) -> None:
        """Called once before the first chunk; may check the scenario (ScenarioError)."""

    def add(self, chunk: Chunk) -> None:
        """Called with every chunk, in order. The chunk's trace and noise are overwritten by
        the next chunk's, or the next run's on this thread (``ChunkBuffers``): a consumer
        copies what it keeps."""

    def finish(self, end: RunEnd) -> Part:
        """Called once after the last chunk; returns this consumer's part of the result."""


def drive(
    context: RunContext, consumers: Sequence[Consumer], progress: Callable[[float], None] | None = None
) -> RunEnd:
    """Start the consumers, step the kernel to the end (or until it stops), feed each chunk
    to every consumer in order, and return how the run ended."""
    start(context, consumers)
    return drive_together([context], [consumers], progress)[0]


def start(context: RunContext, consumers: Sequence[Consumer]) -> None:
    """Start a run's consumers (they may ask for chunk breaks)."""
    for consumer in consumers:
        consumer.start(context)


def lockstep_key(context: RunContext) -> tuple:
    """Runs with equal keys can be driven together (``drive_together``): one structure (the
    observer's too), one length and the same chunk breaks."""
    kernel, sim = context.kernel, context.scenario.simulation
    return (kernel.structure(), context.n_total, sim.chunk_steps, tuple(sorted(context.breaks)))


def drive_together(
    contexts: Sequence[RunContext],
    consumers: Sequence[Sequence[Consumer]],
    progress: Callable[[float], None] | None = None,
) -> list[RunEnd]:
    """The chunk loop of started runs of one ``lockstep_key``, their kernels stepped
    together (``advance_together``): each run gets the chunks it gets alone. A run that stops
    (diverges) leaves the others going; returns how each ended."""
    first = contexts[0]
    sim, n_total = first.scenario.simulation, first.n_total
    ends = sorted(first.breaks | {n_total})
    steps, status = [0] * len(contexts), [L.STATUS_OK] * len(contexts)
    going, k0 = list(range(len(contexts))), 0
    with reused_buffers() as buffers:
        while k0 < n_total and going:
            # A chunk ends at the next parameter change, so events hit their exact sample.
            n = min(sim.chunk_steps, n_total - k0, next(c for c in ends if c > k0) - k0)
            chunks = advance_together([contexts[i].kernel for i in going], k0, n, buffers)
            for i, chunk in zip(going, chunks):
                for consumer in consumers[i]:
                    consumer.add(chunk)
                steps[i], status[i] = k0 + chunk.n, chunk.status
            going = [i for i in going if status[i] == L.STATUS_OK]
            if progress is not None:
                progress((k0 + n) / n_total)
            k0 += n
    return [RunEnd(status[i], steps[i], c.kernel.seconds) for i, c in enumerate(contexts)]
