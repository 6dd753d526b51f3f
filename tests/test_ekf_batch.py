"""EKF runs in lockstep: a batch gives every run the bits it gets alone.

``_core.simulate_ekf_batch`` steps EKF runs of one structure side by side (``docs/kernel.md``,
"EKF observer", "Batches of runs"); ``simulate_ekf`` is a batch of one through the same code.
These tests run batches of runs that differ in their seeds, plant, filter tuning, initial
errors, fading and carousel against each run alone, in every block width, and compare states,
covariances and traces with ``np.array_equal``: no tolerance. A run that diverges stops alone;
runs of another structure are refused. The vector step gives the same bits built for baseline
x86-64 and for AVX2. Then the same through the pipeline (``execute.run_together``) and a sweep.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER, SHORT, short_scenario
from lockstep import Lockstep, N, assert_same, flat, same_result

from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.kernel.ekf_inputs import ekf_kernel_inputs

EKF = {"observer.kind": "ekf"}

# Structures the batch must keep bit for bit: the 13- and 12-state filters, sampled mode with
# everything on, position measurement, the change detector, the ideal compensation.
STRUCTURES = {
    "13-state": {},
    "12-state": {"observer.ekf.rate_derivative": False, "observer.ekf.q_omega": 1.0e3},
    "sampled": {
        "simulation.mode": "sampled",
        "simulation.delay_samples": 2,
        "simulation.predict": True,
        "simulation.sinc_correction": True,
        "simulation.dac_bits": 12,
        "simulation.adc_bits": 14,
    },
    "position": {"noise.measurement": "position"},
    "detector": {"observer.change_detection.enabled": True},
    "use_true": {"controller.use_true_parameters": True},
}

# What differs from run to run of a batch (structure kept).
VARIANTS = [
    {},
    {"plant.kxx": 65.0, "observer.initial_error": 0.1},
    {"observer.ekf.q_params": 1.0e-3, "observer.ekf.r": 1.0e-4, "observer.ekf.p0_omega": 0.5},
    {"noise.sigma": 3e-4},
    {"observer.ekf.fading_memory_s": 0.003, "observer.ekf.fading_decay_s": 0.02},
    {"carousel": (8.7, 0.004, 0.002)},  # set in the record: rate (rad/s), end, fade (s)
]


EKF_KERNEL = Lockstep(EKF, ekf_kernel_inputs, "simulate_ekf", "simulate_ekf_batch")
one_run, alone, batch = EKF_KERNEL.one_run, EKF_KERNEL.alone, EKF_KERNEL.batch


@pytest.mark.parametrize("structure", list(STRUCTURES))
def test_each_ekf_run_of_a_batch_is_bit_identical_to_it_alone(structure):
    base = STRUCTURES[structure]
    runs = [one_run({**base, **v}, seed=10 + i) for i, v in enumerate(VARIANTS)]
    # Nine runs: blocks of 8 and 1, of 4, 4 and 1, of 2 (x 4) and 1 in one batch.
    runs += [one_run(base, seed=s) for s in (99, 7, 3)]
    singles = [alone(run) for run in runs]
    assert all(s[0] == L.STATUS_OK and s[1] == N for s in singles)
    # The runs differ: a batch that mixed up its lanes would fail, not pass by coincidence.
    assert len({s[2].tobytes() for s in singles}) == len(singles)
    for block in (1, 2, 4, 8):
        for got, want in zip(batch(runs, block), singles):
            assert_same(got, want)


def test_a_diverging_ekf_run_stops_alone():
    runs = [one_run({}, seed=s) for s in range(9)]
    p = runs[3][0].copy()
    p["runaway"] = 1e-9  # runs away within a few samples
    runs[3] = (p, *runs[3][1:])
    p = runs[6][0].copy()
    p["ekf_r"] = np.nan  # a non-finite covariance at the first update
    runs[6] = (p, *runs[6][1:])
    singles = [alone(run) for run in runs]
    assert singles[3][0] == L.STATUS_RUNAWAY and singles[3][1] < 10
    assert singles[6][0] == L.STATUS_NONFINITE and singles[6][1] == 1
    assert all(s[0] == L.STATUS_OK and s[1] == N for i, s in enumerate(singles) if i not in (3, 6))
    for block in (8, 4):
        for got, want in zip(batch(runs, block), singles):
            assert_same(got, want)


def test_a_shared_exo_broadcast_over_the_ekf_batch_is_read_in_place():
    runs = [one_run({}, seed=s) for s in range(4)]
    p = np.empty(4, dtype=_core.PARAMS_DTYPE)
    p[:] = runs[0][0]
    state, cov, noise = (np.stack([run[i] for run in runs]) for i in (1, 2, 4))
    exo = np.broadcast_to(runs[0][3], (4, *runs[0][3].shape))  # one rate profile for all
    trace = np.empty((4, N, L.NT))
    _core.simulate_ekf_batch(p, exo, noise, state, cov, trace, 1)
    for b, run in enumerate(runs):
        _, _, s_alone, c_alone, t_alone = alone(run)
        assert np.array_equal(state[b], s_alone) and np.array_equal(cov[b], c_alone)
        assert np.array_equal(trace[b], t_alone)


@pytest.mark.parametrize("other", ["12-state", "sampled", "position"])
def test_ekf_runs_of_different_structure_are_refused(other):
    a, b = one_run({}, seed=1), one_run(STRUCTURES[other], seed=2)
    if other == "12-state":  # the covariances differ in size too: give b a 13 x 13 one
        b = (b[0], b[1], a[2], *b[3:])
    with pytest.raises(ValueError, match="run 1 of the batch differs in structure"):
        batch([a, b], 2)


def test_a_bad_ekf_batch_is_refused():
    run = one_run({}, seed=1)
    with pytest.raises(ValueError, match="block must be 1, 2, 4 or 8"):
        batch([run], 3)
    p, state, cov, exo, noise = run
    with pytest.raises(ValueError, match="cov 169"):
        _core.simulate_ekf_batch(
            p, exo[None], noise[None], state[None], cov[None, :144], np.empty((1, 0, L.NT)), 1
        )


# ---------------------------------------------------------------------------------------------
# The pipeline: EKF runs driven together give the results they give alone.
# ---------------------------------------------------------------------------------------------


def test_ekf_runs_driven_together_equal_each_run_alone(monkeypatch):
    from gyrocli.batch.execute import run_together
    from gyrocli.pipeline.simulate import run

    chunks = {"simulation.chunk_steps": 2000, **EKF}  # five chunks
    scenarios = [short_scenario(seed=s, **{"output.traces": True, **chunks}) for s in (1, 2, 3)]
    scenarios.append(short_scenario(seed=4, **{"plant.kxx": 65.0, **chunks}))  # another plant
    scenarios.append(short_scenario(seed=5, **{"observer.ekf.q_params": 1.0e-3, **chunks}))  # tuning
    scenarios.append(short_scenario(seed=6, **{"simulation.chunk_steps": 2000}))  # Lyapunov: its own group
    scenarios.append(short_scenario(seed=7, **{"observer.ekf.rate_derivative": False, **chunks}))  # alone
    # Two start-up fits: the hand-over between two chunks changes each kernel's record, state
    # and covariance, which the next batched call reads.
    fit = {"observer.startup_fit_s": 0.02, **chunks}
    scenarios += [short_scenario(seed=s, **fit) for s in (8, 10)]  # seeds whose fit is taken
    scenarios.append(short_scenario(seed=11, **{"simulation.runaway_m": 0.5e-6, **chunks}))  # diverges
    sizes, simulate_ekf_batch = [], _core.simulate_ekf_batch

    def counted(p, *args):
        sizes.append(np.asarray(p).size)
        return simulate_ekf_batch(p, *args)

    monkeypatch.setattr(_core, "simulate_ekf_batch", counted)
    together = run_together(scenarios)
    # Six 13-state runs of one length and chunking went through the kernel together, the one
    # that diverged in the first chunk leaving the four calls after it; the start-up fits'
    # pair (their chunks end at the fit) together; the 12-state run alone, a batch of one.
    assert sorted(sizes, reverse=True)[:5] == [6, 5, 5, 5, 5]
    assert 2 in sizes and sizes.count(1) == 5
    assert together[-1].status == "diverged" and together[0].status == "ok"
    assert all(r.metrics.get("startup_fit_taken") for r in together[7:9])
    monkeypatch.undo()
    for got, sc in zip(together, scenarios):
        same_result(got, run(sc))


def test_an_ekf_sweep_in_batches_writes_what_one_run_at_a_time_writes(tmp_path):
    import yaml

    from gyrocli.batch.sweep import load_sweep, run_sweep
    from gyrocli.storage.runfile import read_run

    spec = {
        "base": str(PAPER),
        "set": {**SHORT, **EKF, "output.traces": True},
        "grid": {"observer.ekf.q_omega_dot": [5.0e7, 1.0e8]},
        "seeds": 3,
        "seed": 5,
    }
    path = tmp_path / "mc.yaml"
    path.write_text(yaml.safe_dump(spec))
    sweep = load_sweep(path)
    one = run_sweep(sweep, tmp_path / "one", workers=1, batch=1)
    four = run_sweep(sweep, tmp_path / "four", workers=1, batch=4)
    assert [r["status"] for r in four.runs] == ["ok"] * 6
    for a, b in zip(one.runs, four.runs):
        assert flat(a) == flat(b)
        ra, rb = read_run(tmp_path / "one" / a["file"]), read_run(tmp_path / "four" / b["file"])
        assert ra.traces.keys() == rb.traces.keys() and np.array_equal(ra.time, rb.time)
        for name in ra.traces:
            assert np.array_equal(ra.traces[name], rb.traces[name], equal_nan=True), name
