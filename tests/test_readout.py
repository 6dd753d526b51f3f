"""The readout's compiled pieces against their references, bit for bit: eq. 11 unwrapped in
one pass against the numpy ``orbit_angle`` and ``Unwrapper``; the Butterworth low-pass
(``analysis.filters``, ``analysis._readout``) against scipy.signal (design, steady state,
response, filtering); and a run that imports no scipy.signal.
"""

from __future__ import annotations

import math
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_readout import Unwrapper
from scipy import signal

from gyrocli.analysis import _readout, filters
from gyrocli.analysis.angle import UnwrappedOrbitAngle, orbit_angle, zero_phase

W0 = 2 * np.pi * 3.2e3


def _numpy_arctan2_is_libms() -> bool:
    a, b = np.random.default_rng(0).standard_normal((2, 4096))
    return np.arctan2(a, b).tolist() == [math.atan2(u, v) for u, v in zip(a, b)]


# The compiled pass takes libm's atan2; numpy takes SVML's on AVX-512 CPUs, which rounds
# otherwise: there the numpy readout is no bitwise reference.
needs_libm_arctan2 = pytest.mark.skipif(
    not _numpy_arctan2_is_libms(), reason="numpy's arctan2 is not libm's atan2 on this CPU (SVML)"
)


def orbit(seed: int, n: int, turn_rate: float, noise: float = 0.0):
    """States of an orbit at W0 whose inclination turns at ``turn_rate`` (rad/sample), so
    that the wrapped angle crosses its branch cut; with noise, near-circular orbits too."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    theta, a, b = turn_rate * k, 1e-6, 0.3e-6 * rng.uniform(0, 1)
    t = W0 * k / 200e3
    xe, ye = a * np.cos(t), b * np.sin(t)
    x = xe * np.cos(theta) - ye * np.sin(theta) + noise * rng.standard_normal(n)
    y = xe * np.sin(theta) + ye * np.cos(theta) + noise * rng.standard_normal(n)
    vx = W0 * (-a * np.sin(t) * np.cos(theta) - b * np.cos(t) * np.sin(theta))
    vy = W0 * (-a * np.sin(t) * np.sin(theta) + b * np.cos(t) * np.cos(theta))
    return x, y, vx, vy


def numpy_readout(states, w0, points):
    unwrap = Unwrapper()
    return [unwrap(orbit_angle(*[s[a:b] for s in states], _part(w0, a, b))) for a, b in points]


def _part(w0, a, b):
    return w0 if np.ndim(w0) == 0 else w0[a:b]


def compiled_readout(states, w0, points):
    angle = UnwrappedOrbitAngle()
    return [angle(*[s[a:b] for s in states], _part(w0, a, b)) for a, b in points]


@needs_libm_arctan2
@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**16),
    turn_rate=st.sampled_from([0.0, 1e-4, 3e-3, 0.4]),
    noise=st.sampled_from([0.0, 1e-7, 1e-5]),
    per_sample=st.booleans(),
    points=st.lists(st.integers(1, 2999), max_size=8, unique=True).map(sorted),
)
def test_orbit_angle_unwrapped_is_the_numpy_readout_bit_for_bit(seed, turn_rate, noise, per_sample, points):
    # Slow turns, fast ones (the branch cut crossed many times a chunk: the numpy unwrapper's
    # sample-by-sample path) and noise-dominated orbits, cut into chunks anywhere.
    states = orbit(seed, 3000, turn_rate, noise)
    w0 = W0 * (1 + 1e-3 * np.sin(np.arange(3000) / 50.0)) if per_sample else W0
    bounds = list(zip([0, *points], [*points, 3000]))
    want, got = numpy_readout(states, w0, bounds), compiled_readout(states, w0, bounds)
    assert all(same_bits(g, w) for g, w in zip(got, want))


def test_orbit_angle_unwrapped_is_eq_11_with_libms_atan2():
    # Independent of numpy's arctan2: eq. 11 in Python floats, each operation in that order.
    x, y, vx, vy = orbit(5, 400, 0.0, 1e-7)
    phi = compiled_readout((x, y, vx, vy), W0, [(0, 400)])[0]
    w2 = W0 * W0
    for k in range(400):
        den = (x[k] * x[k] - y[k] * y[k]) * w2 + (vx[k] * vx[k] - vy[k] * vy[k])
        raw = math.atan2((x[k] * w2 * y[k] + vx[k] * vy[k]) * 2.0, den) * 0.5
        assert phi[k] == raw + math.pi * round((phi[k] - raw) / math.pi), k


@needs_libm_arctan2
def test_orbit_angle_unwrapped_keeps_nan_and_the_count_after_it_as_numpy_does():
    x, y, vx, vy = orbit(3, 600, 0.01)
    for at in ([0], [5], [5, 6, 7], [599]):
        xs = x.copy()
        xs[at] = np.nan
        states = (xs, y, vx, vy)
        bounds = [(0, 5), (5, 300), (300, 600)]
        with np.errstate(invalid="ignore"):
            want = numpy_readout(states, W0, bounds)
        got = compiled_readout(states, W0, bounds)
        assert all(same_bits(g, w) for g, w in zip(got, want)), at


def test_orbit_angle_unwrapped_follows_a_turning_orbit():
    # Independent of the numpy readout: an orbit turned by 5 turns comes out 5 turns on.
    n, turns = 20000, 5
    phi = compiled_readout(orbit(1, n, 2 * np.pi * turns / n), W0, [(0, n)])[0]
    assert phi[-1] - phi[0] == pytest.approx(2 * np.pi * turns * (n - 1) / n, abs=1e-6)


# Every order the scenario allows; corners from near DC to near Nyquist, at a few rates.
ORDERS = range(1, 13)
RATIOS = [1e-6, 2.5e-5, 1e-3, 0.01, 0.1, 0.25, 0.3, 0.45, 0.499]
RATES = [1e3, 200e3, 1e6]
DESIGNS = [(order, ratio * fs, fs) for order in ORDERS for ratio in RATIOS for fs in RATES]


def same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("order", ORDERS)
def test_design_steady_state_and_response_are_scipys_bit_for_bit(order):
    for _, cutoff, fs in [d for d in DESIGNS if d[0] == order]:
        ref = signal.butter(order, cutoff, fs=fs, output="sos")
        sos = filters.butter_lowpass(order, cutoff, fs)
        assert same_bits(sos, ref), (order, cutoff, fs)
        assert same_bits(filters.steady_state(sos), signal.sosfilt_zi(ref)), (order, cutoff, fs)
        f = [1e-4 * fs / 2, 0.3 * cutoff, cutoff]
        ref_response = signal.sosfreqz(ref, worN=f, fs=fs)[1]
        assert same_bits(filters.response(sos, f, fs), ref_response), (order, cutoff, fs)


def test_the_design_is_a_butterworth_low_pass():
    # Independent of scipy: -3 dB at the corner, unit gain at DC, maximally flat below.
    fs, cutoff = 200e3, 200.0
    for order in ORDERS:
        sos = filters.butter_lowpass(order, cutoff, fs)
        gain = np.abs(filters.response(sos, [1e-3, cutoff, 2 * cutoff], fs))
        assert gain[0] == pytest.approx(1.0, abs=1e-9)
        assert gain[1] == pytest.approx(2**-0.5, rel=1e-6)
        # |H|^2 = 1 / (1 + (f/fc)^(2N)) with the frequencies pre-warped by the bilinear map.
        ratio = np.tan(np.pi * 2 * cutoff / fs) / np.tan(np.pi * cutoff / fs)
        assert gain[2] == pytest.approx((1 + ratio ** (2 * order)) ** -0.5, rel=1e-6)


@pytest.mark.parametrize("order", [1, 2, 5, 12])
def test_sosfilt_is_scipys_bit_for_bit_and_chunks_add_up(order):
    rng = np.random.default_rng(order)
    sos = filters.butter_lowpass(order, 0.02 * 200e3, 200e3)
    x = rng.standard_normal(5000)
    zi = signal.sosfilt_zi(sos) * x[0]
    ref, ref_zf = signal.sosfilt(sos, x, zi=zi)
    y, zf = _readout.sosfilt(sos, x, zi)
    assert same_bits(y, ref) and same_bits(zf, ref_zf)
    # Two parts from the carried state are the one pass, and the inputs are left as they were.
    first, state = _readout.sosfilt(sos, x[:1234], zi)
    second, state = _readout.sosfilt(sos, x[1234:], state)
    assert same_bits(np.concatenate([first, second]), ref) and same_bits(state, ref_zf)
    assert same_bits(zi, signal.sosfilt_zi(sos) * x[0])


@pytest.mark.parametrize("order", range(1, 9))
def test_band_pass_design_and_group_delay_are_scipys_bit_for_bit(order):
    for fs in (200e3, 1e6):
        for center, half in ((3.2e3, 1e3), (3.2e3, 50.0), (20e3, 15e3), (0.3 * fs, 0.19 * fs)):
            lo, hi = center - half, center + half
            ref = signal.butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")
            sos = filters.butter_bandpass(order, lo, hi, fs)
            assert same_bits(sos, ref), (order, fs, center, half)
            f = [center * (1 - 1e-3), center * (1 + 1e-3)]
            assert same_bits(filters.response(sos, f, fs), signal.sosfreqz(ref, worN=f, fs=fs)[1])
            assert same_bits(filters.steady_state(sos), signal.sosfilt_zi(ref))


def test_zero_phase_is_sosfiltfilt_for_any_float_input():
    sos = filters.butter_lowpass(5, 200.0, 200e3)
    u = np.cumsum(np.random.default_rng(2).standard_normal(3000))
    for x in (u, u.astype(np.float32), u[::-1], np.round(u).astype(np.int64)):
        assert same_bits(zero_phase(sos, x), signal.sosfiltfilt(sos, x))
        assert same_bits(zero_phase(sos, x, 700), signal.sosfiltfilt(sos, x)[700:])


def test_sosfilt_refuses_what_it_cannot_filter():
    sos = filters.butter_lowpass(2, 100.0, 1e3)
    with pytest.raises(ValueError, match="sos is 1x6 and zi 2x2"):
        _readout.sosfilt(sos, np.zeros(10), np.zeros((2, 2)))
    bad = sos.copy()
    bad[0, 3] = 2.0
    with pytest.raises(ValueError, match="a\\[0\\] must be 1"):
        _readout.sosfilt(bad, np.zeros(10), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="edges must lie in"):
        filters.butter_lowpass(3, 500.0, 1e3)
    with pytest.raises(ValueError, match="order must be at least 1"):
        filters.butter_lowpass(0, 100.0, 1e3)
    with pytest.raises(ValueError, match="lower edge"):
        filters.butter_bandpass(2, 300.0, 200.0, 1e3)


def test_a_run_imports_no_scipy_signal(tmp_path):
    # The point of filters.py: a sweep's workers need not import scipy.signal (1.5-2 s),
    # whatever the angle flow, the attribution included.
    code = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, TESTS)
        from conftest import short_scenario
        from gyrocli.pipeline.simulate import run
        for flow in ("lowpass", "bandpass"):
            result = run(short_scenario(**{"angle.flow": flow, "metrics.attribution": True}))
            assert result.metrics["angle_error_std_deg"] is not None
        print("scipy.signal" in sys.modules)
        """
    ).replace("TESTS", repr(str(Path(__file__).parent)))
    # From another folder: `python -c` puts the current one first on sys.path, and a source
    # checkout there has no compiled modules.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False", out.stderr
