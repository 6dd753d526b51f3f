"""The run as a pipeline: every streaming piece, cut into chunks at random points, gives what
one pass gives (bit for bit where the code promises it); the angle offset; the pipeline's own
refusals of scenarios it cannot score.
"""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest
from conftest import short_scenario
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_readout import Unwrapper
from scipy import signal

from gyrocli.analysis.allan import AllanSeries
from gyrocli.analysis.angle import (
    CausalFilter,
    LagLine,
    lowpass,
    steady_state,
    wrap_half_turn_deg,
    zero_phase,
    zero_phase_padding,
)
from gyrocli.analysis.attribution import _Cross
from gyrocli.analysis.metrics import EXTREMES, METRIC_ORDER, POWER, SPREAD, WindowStats, add_computed
from gyrocli.pipeline.chunks import (
    ChunkBuffers,
    Kernel,
    Part,
    RunContext,
    chunk_signals,
    drive,
    running_integral,
    sampled_truth,
)
from gyrocli.pipeline.consumers import EstimateErrors
from gyrocli.pipeline.signals import draw_noise, exogenous, noise_stream
from gyrocli.pipeline.simulate import consumers_for, gather, run
from gyrocli.scenario import ScenarioError

FS = 200e3
N = 3000


def cuts(n: int, max_cuts: int = 12):
    """Sorted distinct split points strictly inside 0 .. n."""
    return st.lists(st.integers(1, n - 1), max_size=max_cuts, unique=True).map(sorted)


def pieces(x: np.ndarray, points: list[int]) -> list[np.ndarray]:
    return np.split(x, points)


def signal_of(seed: int, n: int = N) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0.0, 0.05, n)) + rng.normal(0.0, 1.0)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), seed=st.integers(0, 2**16), order=st.sampled_from([2, 5, 8]))
def test_causal_filter_in_chunks_is_one_pass_bit_for_bit(points, seed, order):
    u = signal_of(seed)
    sos = lowpass(order, 200.0, FS)
    one = CausalFilter(sos)(u)
    f = CausalFilter(sos)
    np.testing.assert_array_equal(np.concatenate([f(c) for c in pieces(u, points)]), one)
    # And one pass is the filter started at rest on the first value, as scipy has it.
    ref = signal.sosfilt(sos, u, zi=signal.sosfilt_zi(sos) * u[0])[0]
    np.testing.assert_array_equal(one, ref)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), seed=st.integers(0, 2**16))
def test_unwrapper_in_chunks_is_one_pass_bit_for_bit(points, seed):
    # Steps under a quarter turn (pi / 2), which the unwrapper follows.
    phi = np.cumsum(np.clip(np.random.default_rng(seed).normal(0.0, 0.5, N), -1.5, 1.5))
    wrapped = 0.5 * np.arctan2(np.sin(2 * phi), np.cos(2 * phi))
    one = Unwrapper()(wrapped)
    u = Unwrapper()
    np.testing.assert_array_equal(np.concatenate([u(c) for c in pieces(wrapped, points)]), one)
    # The true angle comes back, up to its offset.
    np.testing.assert_allclose(one - one[0], phi - phi[0], atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), delay=st.integers(0, 700))
def test_lag_line_in_chunks_is_the_truth_delay_samples_back(points, delay):
    truth = np.arange(N, dtype=float) * 0.25
    line = LagLine(delay)
    got = np.full(N, np.nan)
    k0 = 0
    for chunk in pieces(truth, points):
        first, earlier = line(chunk)
        assert earlier.size == max(chunk.size - first, 0)
        got[k0 + first : k0 + chunk.size] = earlier
        k0 += chunk.size
    want = np.full(N, np.nan)
    want[delay:] = truth[: N - delay]
    np.testing.assert_array_equal(got, want)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), seed=st.integers(0, 2**16))
def test_running_integral_in_chunks_is_one_pass(points, seed):
    inc = np.random.default_rng(seed).normal(0.0, 1e-3, N)
    one, total = running_integral(0.0, inc)
    carry, parts = 0.0, []
    for c in pieces(inc, points):
        out, carry = running_integral(carry, c)
        parts.append(out)
    # The value at each sample start: the sum of the increments before it (round-off apart).
    np.testing.assert_allclose(one, np.r_[0.0, np.cumsum(inc)[:-1]], rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.concatenate(parts), one, rtol=0, atol=1e-14)
    assert carry == pytest.approx(total, abs=1e-14)
    assert total == pytest.approx(math.fsum(inc), abs=1e-14)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), seed=st.integers(0, 2**16), t0=st.floats(0.0, 0.01), span=st.floats(0.0, 0.01))
def test_window_stats_in_chunks_is_one_pass(points, seed, t0, span):
    v = signal_of(seed)
    one = WindowStats(t0, t0 + span, FS)
    one.add(0, v)
    parts = WindowStats(t0, t0 + span, FS)
    k0 = 0
    for c in pieces(v, points):
        parts.add(k0, c)
        k0 += c.size
    inside = v[max(one.i0, 0) : one.i1 + 1]
    assert parts.n == one.n == inside.size
    if not inside.size:
        return
    assert (
        (parts.min, parts.max, parts.first)
        == (one.min, one.max, one.first)
        == (
            inside.min(),
            inside.max(),
            inside[0],
        )
    )
    # Chan's merge of the chunks: the same moments as a two-pass numpy, to round-off.
    for got in (one, parts):
        assert got.mean == pytest.approx(inside.mean(), rel=1e-12, abs=1e-14)
        assert got.std == pytest.approx(inside.std(), rel=1e-9, abs=1e-14)
        assert got.rms == pytest.approx(np.sqrt(np.mean(inside**2)), rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    points=cuts(N), seed=st.integers(0, 2**16), window=st.tuples(st.integers(0, 1500), st.integers(1, 1500))
)
def test_attribution_accumulator_in_chunks_is_one_pass(points, seed, window):
    rng = np.random.default_rng(seed)
    rows = np.cumsum(rng.normal(0.0, 1.0, (4, N)), axis=1) + 50.0
    rows[1] += 0.5 * rows[0]  # a term that correlates with the total
    i0, i1 = window[0], window[0] + window[1]
    one = _Cross(4, i0, i1)
    one.add(0, rows)
    parts = _Cross(4, i0, i1)
    k0 = 0
    for c in np.split(rows, points, axis=1):
        parts.add(k0, c)
        k0 += c.shape[1]
    z = rows[:, i0 : i1 + 1]
    assert parts.n == one.n == z.shape[1]
    tau = np.arange(z.shape[1], dtype=float)
    want_share = [np.cov(z[j], z[0], bias=True)[0, 1] / z[0].var() for j in range(4)]
    want_slope = [np.polyfit(tau, z[j], 1)[0] for j in range(4)] if z.shape[1] > 1 else [math.nan] * 4
    for got in (one, parts):
        std, share, slope = got.result()
        np.testing.assert_allclose(std, z.std(axis=1), rtol=1e-9)
        np.testing.assert_allclose(share, want_share, rtol=1e-9)
        np.testing.assert_allclose(slope, want_slope, rtol=1e-6, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(points=cuts(N), seed=st.integers(0, 2**16), block=st.integers(1, 300))
def test_allan_series_in_chunks_is_one_pass_bit_for_bit(points, seed, block):
    rng = np.random.default_rng(seed)
    angle, rate = rng.normal(0.0, 1.0, N), rng.normal(0.0, 1.0, N)
    window = (0.001, 0.012)
    one = AllanSeries(window, FS, FS / block)
    one.add(0, angle, rate)
    parts = AllanSeries(window, FS, FS / block)
    k0 = 0
    for a, r in zip(pieces(angle, points), pieces(rate, points)):
        parts.add(k0, a, r)
        k0 += a.size
    np.testing.assert_array_equal(parts.block_means(), one.block_means())
    # Each block's mean is the mean of its samples in the window, whole blocks only.
    w = one.window
    inside = np.stack([angle, rate])[:, w.i0 : w.i1 + 1]
    whole = inside.shape[1] // block * block
    want = inside[:, :whole].reshape(2, -1, block).mean(axis=2)
    np.testing.assert_allclose(one.block_means(), want, rtol=1e-13, atol=1e-15)


# The whole run, 20 ms, with every consumer on: attribution, Allan, a parameter event (a
# chunk break of its own), drift (breaks every 5 ms) and traces.
WHOLE = {
    "simulation.duration": 0.02,
    "rate.start_s": 0.004,
    "metrics.angle_window": [0.008, 0.02],
    "metrics.param_window": [0.01, 0.02],
    "metrics.state_window": [0.005, 0.01],
    "metrics.attribution": True,
    "metrics.allan": True,
    "metrics.allan_rate_hz": 20e3,
    "plant.events": [{"time_s": 0.012, "parameter": "dyy", "scale": 2.0}],
    "plant.drift": [{"parameter": "kxx", "kind": "linear", "rate_per_s": 0.5}],
    "plant.drift_update_s": 0.005,
}
# The start-up calibration: the carousel, the fit at 6 ms and the park after it.
CALIBRATED = {
    **WHOLE,
    "plant.events": [],
    "plant.drift": [],
    "observer.startup_fit_s": 0.006,
    "controller.carousel": {"rate_dps": 3000.0, "until_s": 0.005, "fade_s": 0.002},
    "controller.park": {"enabled": True, "axis": "auto", "duration_s": 0.002, "fade_s": 0.001},
}
# Running integrals (the truth, the rate gyro, the carousel's commanded turn, which eq. 11's
# angle has added back) and the window-mean offset are summed chunk by chunk: round-off.
SUMMED = ("phi", "angle_measured", "angle_true", "angle_rate_integrated")


class Recorder:
    """A consumer that notes what the loop hands it, and asks for a break of its own."""

    def __init__(self, split: int) -> None:
        self.split, self.calls, self.spans = split, [], []

    def start(self, context):
        self.calls.append("start")
        context.split_at(self.split)

    def add(self, chunk):
        self.calls.append("add")
        self.spans.append((chunk.k0, chunk.n))
        assert chunk.readout is not None and chunk.readout.measured.size == chunk.n

    def finish(self, end):
        self.calls.append("finish")
        return Part(metrics={"recorded_chunks": len(self.spans)}, extras={"spans": self.spans})


def test_a_consumer_sees_every_sample_once_in_order_and_its_break():
    sc = short_scenario(
        **{
            "simulation.chunk_steps": 3000,
            "plant.events": [{"time_s": 0.02, "parameter": "dyy", "scale": 2.0}],
        }
    )
    context = RunContext(sc, Kernel(sc, None))
    recorder = Recorder(split=1234)
    consumers = [*consumers_for(sc), recorder]
    result = gather(context, consumers, drive(context, consumers))
    assert recorder.calls == ["start"] + ["add"] * len(recorder.spans) + ["finish"]
    starts = [k0 for k0, _ in recorder.spans]
    # Its break, then the event's sample (4000), then chunk_steps at a time from there.
    assert starts == [0, 1234, 4000, 7000]
    assert sum(n for _, n in recorder.spans) == result.steps == 10_000
    assert all(k0 + n == nxt for (k0, n), nxt in zip(recorder.spans, starts[1:]))
    # Its part is in the result, after the metrics the run reports in their usual order.
    assert list(result.metrics)[: len(METRIC_ORDER)] == list(METRIC_ORDER)
    assert list(result.metrics)[-1] == "recorded_chunks" and result.extras["spans"] == recorder.spans


def run_cut(sc, points: list[int], chunk_steps: int):
    """``run``, with the chunks also ending at ``points``."""
    sc = sc.model_copy(deep=True)
    sc.simulation.chunk_steps = chunk_steps
    context = RunContext(sc, Kernel(sc, None))
    for k in points:
        context.split_at(k)
    consumers = consumers_for(sc)
    return gather(context, consumers, drive(context, consumers))


def numbers(metrics: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in metrics.items():
        if isinstance(v, dict):
            out.update(numbers(v, f"{prefix}{k}."))
        elif k not in ("kernel_seconds", "wall_seconds"):
            out[prefix + k] = v
    return out


@pytest.fixture(scope="module")
def one_pass():
    return {
        name: run(short_scenario(**extra)) for name, extra in (("whole", WHOLE), ("calibrated", CALIBRATED))
    }


@pytest.mark.parametrize("case", ["whole", "calibrated"])
@settings(max_examples=6, deadline=None)
@given(points=cuts(4000, 8), chunk_steps=st.integers(1000, 5000))
def test_whole_run_in_random_chunks_is_one_pass(one_pass, case, points, chunk_steps):
    whole = one_pass[case]
    parts = run_cut(whole.scenario, points, chunk_steps)
    assert parts.status == whole.status == "ok"
    np.testing.assert_array_equal(parts.final_state, whole.final_state)
    np.testing.assert_array_equal(parts.final_gamma, whole.final_gamma)
    assert list(parts.traces) == list(whole.traces)
    for name, value in whole.traces.items():
        if name in SUMMED:
            np.testing.assert_allclose(parts.traces[name], value, rtol=0, atol=1e-11, err_msg=name)
        elif name.startswith("angle_error"):
            # The attribution's terms are filtered running integrals, some of them differences
            # of angles near 100 deg: round-off of 1e-11 deg.
            np.testing.assert_allclose(parts.traces[name], value, rtol=1e-9, atol=1e-10, err_msg=name)
        else:
            np.testing.assert_array_equal(parts.traces[name], value, err_msg=name)
    got, want = numbers(parts.metrics), numbers(whole.metrics)
    assert got.keys() == want.keys()
    for key, value in want.items():
        if isinstance(value, float):
            assert got[key] == pytest.approx(value, rel=1e-7, abs=1e-12), key
        else:
            assert got[key] == value, key
    np.testing.assert_allclose(
        parts.extras["allan"]["angle"]["adev"], whole.extras["allan"]["angle"]["adev"], rtol=1e-7
    )


def test_whole_run_cut_fine_is_one_pass(one_pass):
    """Chunks of a few samples, the one-sample chunk included, at the edges that matter."""
    whole = one_pass["whole"]
    points = sorted({1, 2, 3, 517, 518, 1600, 1601, 2399, 2400, 2401, 3999})
    parts = run_cut(whole.scenario, points, 1000)
    np.testing.assert_array_equal(parts.final_state, whole.final_state)
    np.testing.assert_array_equal(parts.traces["th_omega"], whole.traces["th_omega"])
    np.testing.assert_allclose(parts.traces["angle_measured"], whole.traces["angle_measured"], atol=1e-11)
    for key in ("angle_error_std_deg", "angle_offset_deg", "event_angle_bias_deg", "omega_error_std_dps"):
        if whole.metrics[key] is None:  # not measured in one pass: not in parts either
            assert parts.metrics[key] is None, key
        else:
            assert parts.metrics[key] == pytest.approx(whole.metrics[key], rel=1e-9), key
    assert parts.metrics["attribution"]["total_std_deg"] == pytest.approx(
        whole.metrics["attribution"]["total_std_deg"], rel=1e-9
    )


@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_half_turn_wrap_lands_in_its_branch(angle):
    wrapped = wrap_half_turn_deg(angle)
    assert -90.0 < wrapped <= 90.0
    turns = (angle - wrapped) / 180.0
    assert turns == pytest.approx(round(turns), abs=1e-9)


def test_half_turn_wrap_edges():
    assert wrap_half_turn_deg(90.0) == 90.0
    assert wrap_half_turn_deg(-90.0) == 90.0
    assert wrap_half_turn_deg(-183.75) == pytest.approx(-3.75)
    assert wrap_half_turn_deg(270.0) == 90.0
    assert wrap_half_turn_deg(0.0) == 0.0


def test_angle_offset_is_the_readouts_mean_error_modulo_half_turns():
    """Recomputed from the stored eq. 11 angle with scipy's own filter and the lag shift."""
    res = run(short_scenario())
    assert "angle_error_mean_deg" not in res.metrics
    sc, m = res.scenario, res.metrics
    fs = sc.simulation.sample_rate
    sos = lowpass(sc.angle.order, sc.angle.cutoff_hz, fs)
    phi = res.traces["phi"]
    measured = -signal.sosfilt(sos, phi, zi=signal.sosfilt_zi(sos) * phi[0])[0]
    delay = int(round(m["lag_s"] * fs))
    t0, t1 = sc.metrics.angle_window
    k = np.arange(delay, phi.size)
    inside = k[(k - delay >= round(t0 * fs)) & (k - delay <= round(t1 * fs))]
    mean = float(np.mean(measured[inside] - res.traces["angle_true"][inside - delay]))
    assert abs(mean) > 90.0  # the unwrapped mean carries half turns on this case
    assert m["angle_offset_deg"] == pytest.approx(wrap_half_turn_deg(mean), abs=1e-9)
    assert -90.0 < m["angle_offset_deg"] <= 90.0
    # The stored measured angle keeps the unwrapped offset removed: its error's mean is zero.
    err = res.traces["angle_measured"][inside] - res.traces["angle_true"][inside - delay]
    assert float(np.mean(err)) == pytest.approx(0.0, abs=1e-9)


def one_line_error(sc) -> str:
    with pytest.raises(ScenarioError) as exc:
        run(sc)
    assert "\n" not in str(exc.value)
    return str(exc.value)


def test_a_run_shorter_than_one_sample_is_refused():
    sc = short_scenario()
    sc.simulation.duration = 1e-7
    assert "simulation.duration" in one_line_error(sc)


def test_a_run_shorter_than_the_angle_filter_is_refused():
    sc = short_scenario()
    sc.simulation.duration = 5e-5  # 10 samples; the 5th-order filter's padding is 18
    sc.metrics.angle_window = sc.metrics.param_window = sc.metrics.state_window = (0.0, 5e-5)
    msg = one_line_error(sc)
    assert "simulation.duration" in msg and "angle.order" in msg


@pytest.mark.parametrize("key", ["angle_window", "param_window", "state_window"])
def test_a_window_outside_the_run_is_refused(key):
    sc = short_scenario()
    setattr(sc.metrics, key, (2.0, 3.0))  # past validation, as a library caller could
    msg = one_line_error(sc)
    assert f"metrics.{key}" in msg and "simulation.duration" in msg


def test_a_start_up_fit_without_enough_record_is_refused():
    sc = short_scenario()
    sc.observer.startup_fit_s = 1.5e-5  # 3 samples: 4 readings for 12 unknowns
    assert "observer.startup_fit_s" in one_line_error(sc)


def test_a_short_run_without_traces_scores_what_it_can():
    """Shorter than the lag: no lag-compensated sample, so those metrics are null, not a crash."""
    window = (0.0, 1.5e-4)
    res = run(
        short_scenario(
            **{
                "simulation.duration": 1.5e-4,
                "rate.start_s": 0.0,
                "metrics.angle_window": window,
                "metrics.param_window": window,
                "metrics.state_window": window,
                "metrics.attribution": True,
                "metrics.allan": True,
                "output.traces": False,
            }
        )
    )
    assert res.status == "ok" and res.steps == 30 and res.traces == {}
    assert res.metrics["angle_error_std_deg"] is None and res.metrics["angle_offset_deg"] is None
    assert res.metrics["angle_error_std_uncompensated_deg"] is not None
    assert res.metrics["attribution"] == {"ideal_compensation_angle_error_std_deg": None}


# --- Work shared, skipped or done in place: the same bits as the plain computation ---------


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16), t0=st.floats(0.0, 0.01), span=st.floats(0.0, 0.01))
def test_window_stats_keep_only_what_they_report_with_the_same_bits(seed, t0, span):
    v = signal_of(seed)
    full = WindowStats(t0, t0 + span, FS)
    full.add(0, v)
    for keep in ({SPREAD}, {POWER}, {EXTREMES}, {SPREAD, EXTREMES}, set()):
        part = WindowStats(t0, t0 + span, FS, keep)
        part.add(0, v)
        assert (part.n, part.mean) == (full.n, full.mean)
        kept = {
            SPREAD: ("std",),
            POWER: ("rms",),
            EXTREMES: ("max_abs_about_mean", "max_abs_about_first"),
        }
        for what, props in kept.items():
            for prop in props:
                if what in keep:
                    assert getattr(part, prop) == getattr(full, prop) or not full.n
                else:
                    with pytest.raises(ValueError, match="not kept"):
                        getattr(part, prop)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    k0=st.integers(0, 2 * N),
    windows=st.lists(st.tuples(st.floats(0.0, 0.03), st.floats(0.0, 0.01)), min_size=1, max_size=3),
)
def test_add_computed_gives_what_adding_the_whole_chunk_gives(seed, k0, windows):
    v = signal_of(seed)
    whole = [WindowStats(t0, t0 + span, FS) for t0, span in windows]
    lazy = [WindowStats(t0, t0 + span, FS) for t0, span in windows]
    asked = []
    for w in whole:
        w.add(k0, v * 3.0)
    add_computed(lazy, k0, v.size, lambda s: (asked.append(s), v[s] * 3.0)[1])
    for a, b in zip(whole, lazy):
        assert (a.n, a.mean, a.m2, a.sumsq, a.min, a.max, a.first) == (
            b.n,
            b.mean,
            b.m2,
            b.sumsq,
            b.min,
            b.max,
            b.first,
        )
    # Only the samples some window holds were computed, none at all for a chunk outside them.
    inside = [s for s in (w.slice(k0, v.size) for w in whole) if s.start < s.stop]
    if inside:
        assert asked == [slice(min(s.start for s in inside), max(s.stop for s in inside))]
    else:
        assert asked == []


def test_chunk_signals_are_shared_read_only_and_what_exogenous_gives():
    sc = short_scenario()
    first = chunk_signals(sc, 0, 2000)
    np.testing.assert_array_equal(first.exo, exogenous(sc, 0, 2000))
    with pytest.raises(ValueError, match="read-only"):
        first.exo[0, 0] = 1.0
    # Another seed has the same signals: computed once; another rate profile has its own.
    assert chunk_signals(sc.model_copy(update={"seed": 7}), 0, 2000) is first
    other = sc.model_copy(deep=True)
    other.rate.amplitude_dps = 2.0 * sc.rate.amplitude_dps
    assert chunk_signals(other, 0, 2000) is not first
    # The truth they give is sampled_truth's, computed once for each carry.
    dt = 1.0 / sc.simulation.sample_rate
    omega, truth, carry = first.truth(1500, 1, dt, 0.25)
    ref = sampled_truth(first.exo, 1500, 1, dt, 0.25)
    np.testing.assert_array_equal(omega, ref[0])
    np.testing.assert_array_equal(truth, ref[1])
    assert carry == ref[2] and first.truth(1500, 1, dt, 0.25)[1] is truth
    assert not truth.flags.writeable


def test_a_run_is_the_same_whatever_ran_before_it_in_the_process():
    sc = short_scenario()
    other = sc.model_copy(deep=True)
    other.rate.amplitude_dps = 0.5 * sc.rate.amplitude_dps
    fresh = run(sc).metrics
    run(other)  # fills the shared signals with another profile's
    again = run(sc).metrics
    for key in ("wall_seconds", "kernel_seconds"):
        fresh.pop(key), again.pop(key)
    assert again == fresh


def test_chunk_buffers_are_reused_and_advance_alone_gets_new_arrays():
    sc = short_scenario()
    buffers = ChunkBuffers()
    a = Kernel(sc, None).advance(0, 1000, buffers)
    b = Kernel(sc, None).advance(0, 800, buffers)
    assert np.shares_memory(a.trace, b.trace)  # the second chunk overwrote the first
    kernel = Kernel(sc, None)
    c, d = kernel.advance(0, 1000), kernel.advance(1000, 1000)
    assert not np.shares_memory(c.trace, d.trace)
    np.testing.assert_array_equal(Kernel(sc, None).advance(0, 1000).trace, c.trace)
    # The noise drawn into a buffer is the noise drawn new.
    out = np.empty((3, 500, 2))
    drawn = draw_noise(noise_stream(4), 0.5, 500, out=out[1])
    assert drawn.base is not None and np.shares_memory(drawn, out)
    np.testing.assert_array_equal(drawn, draw_noise(noise_stream(4), 0.5, 500))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), tol=st.floats(1e-4, 0.5), nan_at=st.integers(-1, 999))
def test_the_convergence_check_finds_the_last_sample_out_of_tolerance(seed, tol, nan_at):
    rng = np.random.default_rng(seed)
    rel = rng.normal(0.0, 0.2, 1000) * np.exp(-np.arange(1000) / rng.uniform(10, 500))
    if nan_at >= 0:
        rel[nan_at] = np.nan  # NaN is out of tolerance
    check = EstimateErrors()
    check.tol, check.last_unconverged = tol, 5
    check._check_tolerance(40, rel)
    bad = np.flatnonzero(~(np.abs(rel) <= tol))
    assert check.last_unconverged == (40 + int(bad[-1]) if bad.size else 5)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), order=st.sampled_from([2, 5, 8]), start=st.integers(0, N - 1))
def test_zero_phase_from_a_sample_on_is_scipys_sosfiltfilt_bit_for_bit(seed, order, start):
    u = signal_of(seed)
    sos = lowpass(order, 200.0, FS)
    np.testing.assert_array_equal(zero_phase(sos, u, start), signal.sosfiltfilt(sos, u)[start:])
    np.testing.assert_array_equal(steady_state(sos), signal.sosfilt_zi(sos))  # cached, read-only
    assert not steady_state(sos).flags.writeable
    # Its padding is sosfiltfilt's: one sample more is the shortest signal it takes.
    pad = zero_phase_padding(sos)
    zero_phase(sos, u[: pad + 1])
    with pytest.raises(ValueError):
        signal.sosfiltfilt(sos, u[:pad])


def _unwrapped_sample_by_sample(phi: np.ndarray, turns: int = 0, prev: float | None = None) -> np.ndarray:
    """The unwrapping written out: pi times the running count of half-turn jumps, every sample."""
    steps = np.diff(phi, prepend=phi[0] if prev is None else prev)
    return phi + np.pi * (turns - np.cumsum(np.rint(steps / np.pi).astype(np.int64)))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**16), jumps=st.integers(0, 300), points=cuts(N, 4))
def test_unwrapper_segment_by_segment_has_the_bits_of_the_count_sample_by_sample(seed, jumps, points):
    rng = np.random.default_rng(seed)
    # An inclination wrapped into (-pi/2, pi/2]: few jumps, or many (an orbit on the branch cut).
    phi = np.cumsum(rng.normal(0.0, 0.05, N)) + rng.normal(0.0, 1.0)
    phi[rng.integers(0, N, jumps)] += rng.choice([-1.0, 1.0], jumps) * np.pi * 0.99
    phi = (phi + np.pi / 2) % np.pi - np.pi / 2
    np.testing.assert_array_equal(Unwrapper()(phi), _unwrapped_sample_by_sample(phi))
    unwrap = Unwrapper()
    parts = [unwrap(c) for c in pieces(phi, points)]
    np.testing.assert_array_equal(np.concatenate(parts), _unwrapped_sample_by_sample(phi))


def test_chunk_buffers_are_kept_per_thread_within_a_bound(monkeypatch):
    from gyrocli.pipeline import chunks

    monkeypatch.setattr(chunks, "_SPARE", threading.local())
    with chunks.reused_buffers() as outer:
        outer.take("trace", (1000,))
        with chunks.reused_buffers() as inner:  # a loop inside a loop: its own buffers
            assert inner is not outer
    with chunks.reused_buffers() as again:
        assert again is inner or again is outer  # one set kept, reused by the next run
        again.take("trace", (chunks.KEEP_AT_MOST // 8 + 1,))  # grown past the bound
    with chunks.reused_buffers() as fresh:
        assert fresh is not again and fresh.nbytes == 0  # let go, not kept
    seen = []
    thread = threading.Thread(target=lambda: seen.append(chunks.reused_buffers().__enter__()))
    thread.start()
    thread.join()
    assert seen[0] is not fresh  # another thread, other buffers
