"""The readout's own Butterworth low-pass (``analysis.filters``, ``analysis._readout``)
against scipy.signal, bit for bit: its design, steady state, response and filtering; and a
run that imports no scipy.signal.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from gyrocli.analysis import filters
from gyrocli.analysis._readout import sosfilt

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
        assert same_bits(filters.response(sos, f, fs), signal.sosfreqz(ref, worN=f, fs=fs)[1]), (order, cutoff, fs)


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
    y, zf = sosfilt(sos, x, zi)
    assert same_bits(y, ref) and same_bits(zf, ref_zf)
    # Two parts from the carried state are the one pass, and the inputs are left as they were.
    first, state = sosfilt(sos, x[:1234], zi)
    second, state = sosfilt(sos, x[1234:], state)
    assert same_bits(np.concatenate([first, second]), ref) and same_bits(state, ref_zf)
    assert same_bits(zi, signal.sosfilt_zi(sos) * x[0])


def test_sosfilt_refuses_what_it_cannot_filter():
    sos = filters.butter_lowpass(2, 100.0, 1e3)
    with pytest.raises(ValueError, match="sos is 1x6 and zi 2x2"):
        sosfilt(sos, np.zeros(10), np.zeros((2, 2)))
    bad = sos.copy()
    bad[0, 3] = 2.0
    with pytest.raises(ValueError, match="a\\[0\\] must be 1"):
        sosfilt(bad, np.zeros(10), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="corner must lie"):
        filters.butter_lowpass(3, 500.0, 1e3)


def test_a_run_imports_no_scipy_signal():
    # The point of the module: a sweep's workers need not import scipy.signal (1.5-2 s).
    code = textwrap.dedent(
        """
        import sys
        sys.path.insert(0, {tests!r})
        from conftest import short_scenario
        from gyrocli.pipeline.simulate import run
        result = run(short_scenario())
        assert result.metrics["angle_error_std_deg"] is not None
        print("scipy.signal" in sys.modules)
        """
    ).format(tests=str(Path(__file__).parent))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr
