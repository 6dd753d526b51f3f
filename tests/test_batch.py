"""Runs in lockstep: a batch gives every run the bits it gets alone.

``_core.simulate_batch`` steps runs of one structure side by side (``docs/kernel.md``,
"Batches"); a single run is a batch of one through the same code. These tests run batches of
runs that differ in their seeds, plant, gains, initial errors and carousel against each run
alone, in every block width, and compare states, gains and traces with ``np.array_equal``:
no tolerance. Then the same through the pipeline (``execute.run_together``) and a sweep.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PAPER, SHORT, short_scenario
from lockstep import Lockstep, N, assert_same, flat, same_result

from gyrocli.kernel import _core
from gyrocli.kernel import layout as L
from gyrocli.kernel.inputs import kernel_inputs

# Structures the batch must keep bit for bit: the paper's, sampled mode with everything on,
# position measurement, the change detector, the ideal compensation.
STRUCTURES = {
    "paper": {},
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
    {"plant.kxx": 65.0, "observer.l31": 6.0e3},
    {"observer.initial_error": 0.1},
    {"noise.sigma": 3e-4},
    {"carousel": (8.7, 0.004, 0.002)},  # set in the record: rate (rad/s), end, fade (s)
]


LYAPUNOV = Lockstep({}, kernel_inputs, "simulate", "simulate_batch")
one_run, alone, batch = LYAPUNOV.one_run, LYAPUNOV.alone, LYAPUNOV.batch


def base_overrides(structure: str, variant: dict) -> dict:
    return {**STRUCTURES[structure], **variant}


@pytest.mark.parametrize("structure", list(STRUCTURES))
def test_each_run_of_a_batch_is_bit_identical_to_it_alone(structure):
    runs = [one_run(base_overrides(structure, v), seed=10 + i) for i, v in enumerate(VARIANTS)]
    # Seven runs: blocks of 4, 2 and 1 in one batch, and every width on its own.
    runs += [one_run(base_overrides(structure, {}), seed=99), one_run(base_overrides(structure, {}), seed=7)]
    singles = [alone(run) for run in runs]
    for block in (1, 2, 4, 8):
        for got, want in zip(batch(runs, block), singles):
            assert_same(got, want)


def test_a_diverging_run_stops_alone():
    runs = [one_run({}, seed=s) for s in range(9)]
    p = runs[3][0].copy()
    p["runaway"] = 1e-9  # runs away within a few samples
    runs[3] = (p, *runs[3][1:])
    singles = [alone(run) for run in runs]
    assert singles[3][0] == L.STATUS_RUNAWAY and singles[3][1] < 10
    assert all(s[0] == L.STATUS_OK and s[1] == N for i, s in enumerate(singles) if i != 3)
    for got, want in zip(batch(runs, 8), singles):
        assert_same(got, want)


def test_a_shared_input_broadcast_over_the_batch_is_read_in_place():
    runs = [one_run({}, seed=s) for s in range(4)]
    p = np.empty(4, dtype=_core.PARAMS_DTYPE)
    p[:] = runs[0][0]
    state, gamma, noise = (np.stack([run[i] for run in runs]) for i in (1, 2, 4))
    exo = np.broadcast_to(runs[0][3], (4, *runs[0][3].shape))  # one rate profile for all
    trace = np.empty((4, N, L.NT))
    _core.simulate_batch(p, exo, noise, state, gamma, trace, 1)
    for b, run in enumerate(runs):
        status, steps, s_alone, g_alone, t_alone = alone(run)
        assert np.array_equal(state[b], s_alone) and np.array_equal(trace[b], t_alone)


def test_runs_of_different_structure_are_refused():
    a, b = one_run({}, seed=1), one_run(STRUCTURES["sampled"], seed=2)
    with pytest.raises(ValueError, match="run 1 of the batch differs in structure"):
        batch([a, b], 2)


def test_a_bad_block_width_is_refused():
    with pytest.raises(ValueError, match="block must be 1, 2, 4 or 8"):
        batch([one_run({}, seed=1)], 3)


# ---------------------------------------------------------------------------------------------
# The pipeline: runs driven together give the results they give alone.
# ---------------------------------------------------------------------------------------------


def test_runs_driven_together_equal_each_run_alone(monkeypatch):
    from gyrocli.batch.execute import run_together
    from gyrocli.pipeline.simulate import run

    chunks = {"simulation.chunk_steps": 2000}  # five chunks: the diverged run leaves the later calls
    scenarios = [short_scenario(seed=s, **{"output.traces": True, **chunks}) for s in (1, 2, 3)]
    scenarios.append(short_scenario(seed=4, **{"plant.kxx": 65.0, **chunks}))  # another plant, same structure
    scenarios.append(short_scenario(seed=5, **{"rate": {"kind": "constant", "value_dps": 50.0}, **chunks}))
    scenarios.append(short_scenario(seed=6, **{"observer.kind": "ekf"}))  # driven alone
    scenarios.append(short_scenario(seed=7, **STRUCTURES["sampled"]))  # a structure of its own
    diverging = short_scenario(
        seed=8,
        **{"simulation.runaway_m": 0.5e-6, **chunks},  # inside the first chunk
    )
    scenarios.append(diverging)
    sizes, simulate_batch = [], _core.simulate_batch

    def counted(p, *args):
        sizes.append(np.asarray(p).size)
        return simulate_batch(p, *args)

    monkeypatch.setattr(_core, "simulate_batch", counted)
    together = run_together(scenarios)
    # The six continuous Lyapunov runs went through the kernel together; the one that diverged
    # in the first chunk left the four calls after it; the sampled run went alone.
    assert sizes == [6, 5, 5, 5, 5, 1]
    assert together[-1].status == "diverged" and together[0].status == "ok"
    monkeypatch.undo()
    for got, sc in zip(together, scenarios):
        same_result(got, run(sc))


def test_a_sweep_in_batches_writes_what_one_run_at_a_time_writes(tmp_path):
    import yaml

    from gyrocli.batch.sweep import load_sweep, run_sweep
    from gyrocli.storage.runfile import read_run

    spec = {
        "base": str(PAPER),
        "set": {**SHORT, "output.traces": True},
        "grid": {"observer.l31": [5.0e3, 6.0e3]},
        "seeds": 3,
        "seed": 5,
    }
    path = tmp_path / "mc.yaml"
    path.write_text(yaml.safe_dump(spec))
    sweep = load_sweep(path)
    one = run_sweep(sweep, tmp_path / "one", workers=1, batch=1)
    two = run_sweep(sweep, tmp_path / "two", workers=2, batch=4)
    assert [r["status"] for r in two.runs] == ["ok"] * 6
    for a, b in zip(one.runs, two.runs):
        assert flat(a) == flat(b)
        ra, rb = read_run(tmp_path / "one" / a["file"]), read_run(tmp_path / "two" / b["file"])
        assert ra.traces.keys() == rb.traces.keys() and np.array_equal(ra.time, rb.time)
        for name in ra.traces:
            assert np.array_equal(ra.traces[name], rb.traces[name], equal_nan=True), name
    # --resume after losing two runs' files: exactly those are redone, in one batch.
    for rec in two.runs[1:3]:
        (tmp_path / "two" / rec["file"]).unlink()
    again = run_sweep(sweep, tmp_path / "two", workers=1, resume=True, batch=4)
    assert again.summary["resumed"] == 4
    assert [flat(r) for r in again.runs] == [flat(r) for r in one.runs]
