"""Sweeps: expansion, seeding, random draws, executors (1 == 2 workers == Dask), resume, CLI.

Every simulated case is the paper's scenario cut to 50 ms (a few hundredths of a second
each), so the whole file runs in well under a minute on two cores.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from conftest import SHORT  # 50 ms of the paper's case, every window inside it
from typer.testing import CliRunner

from gyrocli.analysis.metrics import flatten
from gyrocli.batch.sweep import (
    AGGREGATES_CSV,
    AGGREGATES_JSON,
    MANIFEST,
    SUMMARY_CSV,
    SUMMARY_H5,
    derive_seeds,
    execute,
    grid_points,
    load_sweep,
    metric_stats,
    run_sweep,
)
from gyrocli.cli.main import app
from gyrocli.pipeline.simulate import run
from gyrocli.scenario import ScenarioError, load_scenario
from gyrocli.storage.runfile import is_complete, read_metrics

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "configs" / "paper.yaml"
BAD = Path(__file__).resolve().parent / "data" / "bad_sweep"
TIMING = ("wall_seconds", "kernel_seconds", "output")


def write_sweep(folder: Path, name: str = "sweep", **body) -> Path:
    """A sweep file on the short paper case; ``body`` adds or replaces top-level keys."""
    spec = {"base": str(PAPER), "set": dict(SHORT), **body}
    if "set" in body:
        spec["set"] = {**SHORT, **body["set"]}
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec, sort_keys=False))
    return path


def stable(metrics: dict) -> dict:
    """Flat metrics without timing (the only values allowed to differ between executors)."""
    return {k: v for k, v in flatten(metrics).items() if k not in TIMING}


# ---------------------------------------------------------------------------- expansion


def test_grid_is_a_cartesian_product_first_key_slowest():
    points = grid_points({"a": [1, 2], "b": ["x", "y", "z"]})
    assert points == [
        {"a": 1, "b": "x"},
        {"a": 1, "b": "y"},
        {"a": 1, "b": "z"},
        {"a": 2, "b": "x"},
        {"a": 2, "b": "y"},
        {"a": 2, "b": "z"},
    ]
    assert grid_points({}) == [{}]


def test_expansion_points_seeds_files_and_overrides(tmp_path):
    path = write_sweep(
        tmp_path,
        grid={"noise.sigma": [1e-5, 2e-5, 4e-5], "observer.initial_error": [0.1, {"m": 0.2}]},
        seeds=4,
        seed=11,
    )
    sw = load_sweep(path)
    assert len(sw.points) == 6 and len(sw.runs) == 24
    assert sw.seeds == derive_seeds(11, 4)
    files = [r.file for r in sw.runs]
    assert len(set(files)) == 24 and files[0] == "runs/p0-s0.h5" and files[-1] == "runs/p5-s3.h5"
    r = sw.runs[5]  # point 1, seed 1
    assert (r.point, r.seed_index, r.seed) == (1, 1, sw.seeds[1])
    assert r.overrides == {"noise.sigma": 1e-5, "observer.initial_error": {"m": 0.2}}
    assert r.scenario["noise"]["sigma"] == 1e-5
    assert r.scenario["observer"]["initial_error"] == {"m": 0.2}
    assert r.scenario["seed"] == r.seed
    assert r.scenario["simulation"]["duration"] == 0.05  # `set` applied
    assert r.scenario["output"]["traces"] is False  # sweeps store metrics only by default


def test_traces_on_request_and_base_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "case.yaml").write_text(PAPER.read_text())
    spec = {"base": "sub/case.yaml", "set": {**SHORT, "output.traces": True}}
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(spec))
    sw = load_sweep(path)
    assert sw.base == tmp_path / "sub" / "case.yaml"
    assert sw.runs[0].scenario["output"]["traces"] is True
    assert len(sw.runs) == 1 and sw.runs[0].seed == 1  # no seeds: the base scenario's own


def test_derived_seeds_are_distinct_deterministic_and_prefix_stable():
    s = derive_seeds(2011, 50)
    assert len(set(s)) == 50 and all(0 <= x < 2**32 for x in s)
    assert derive_seeds(2011, 50) == s and derive_seeds(2011, 20) == s[:20]
    assert derive_seeds(2012, 5) != s[:5]


def test_explicit_seed_list_reproduces_gyro_run(tmp_path):
    path = write_sweep(tmp_path, grid={"noise.sigma": [3e-5]}, seeds=[5, 17])
    sw = load_sweep(path)
    assert [r.seed for r in sw.runs] == [5, 17]
    res = run_sweep(sw, tmp_path / "out", workers=1)
    # The same run done alone, as `gyro run paper.yaml --seed 17 --set ...` would.
    alone = run(load_scenario(PAPER, {**SHORT, "output.traces": False, "noise.sigma": 3e-5, "seed": 17})[0])
    assert stable(res.runs[1]["metrics"]) == stable(alone.metrics)
    assert stable(res.runs[0]["metrics"]) != stable(alone.metrics)


def test_random_draws_deterministic_per_run_and_separate_from_noise(tmp_path):
    body = {
        "grid": {"noise.sigma": [1e-5, 2e-5]},
        "seeds": 200,
        "seed": 3,
        "random": {
            "plant.kxx": {"dist": "normal", "rel_std": 0.05},
            "plant.dxx": {"dist": "uniform", "low": 3e-6, "high": 4e-6},
        },
    }
    sw = load_sweep(write_sweep(tmp_path, "a", **body))
    again = load_sweep(write_sweep(tmp_path, "b", **body))
    kxx = np.array([r.overrides["plant.kxx"] for r in sw.runs if r.point == 0])
    dxx = np.array([r.overrides["plant.dxx"] for r in sw.runs if r.point == 0])
    assert [r.overrides for r in sw.runs] == [r.overrides for r in again.runs]
    assert len(set(kxx)) == 200
    assert abs(kxx.mean() / 63.96 - 1) < 0.02 and 0.04 < kxx.std() / 63.96 < 0.06
    assert dxx.min() >= 3e-6 and dxx.max() <= 4e-6
    # Common random numbers: a seed gets the same draw at every grid point.
    kxx1 = [r.overrides["plant.kxx"] for r in sw.runs if r.point == 1]
    assert list(kxx) == kxx1
    # Adding a key leaves the other key's draws alone.
    only = load_sweep(
        write_sweep(tmp_path, "c", **{**body, "random": {"plant.kxx": {"dist": "normal", "rel_std": 0.05}}})
    )
    assert [r.overrides["plant.kxx"] for r in only.runs] == [r.overrides["plant.kxx"] for r in sw.runs]
    # The draws do not consume the noise stream: a run with a drawn value equals the plain
    # run with that value set by hand.
    r = sw.runs[7]
    res = execute({"index": 0, "scenario": r.scenario, "path": str(tmp_path / "r.h5")})
    hand = run(
        load_scenario(
            PAPER,
            {
                **SHORT,
                "output.traces": False,
                "noise.sigma": 1e-5,
                "plant.kxx": r.overrides["plant.kxx"],
                "plant.dxx": r.overrides["plant.dxx"],
                "seed": r.seed,
            },
        )[0]
    )
    assert stable(res["metrics"]) == stable(hand.metrics)


def test_metric_stats():
    st = metric_stats([1.0, 2.0, 3.0, None, 4.0])
    assert st["median"] == 2.5 and st["mean"] == 2.5 and st["n"] == 4
    assert st["std"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    assert st["p5"] == pytest.approx(1.15) and st["p95"] == pytest.approx(3.85)
    assert metric_stats([])["median"] is None and metric_stats([1.0])["std"] is None


# ---------------------------------------------------------------------------- executors


# 100 ms with windows of 16 k and 12 k samples: long enough for the reductions over a window
# to take the paths (multi-threaded BLAS, for one) whose round-off could depend on the process.
LONGER = {
    "simulation.duration": 0.1,
    "metrics.angle_window": [0.02, 0.1],
    "metrics.param_window": [0.04, 0.1],
}


@pytest.fixture(scope="module")
def mc_sweep(tmp_path_factory):
    folder = tmp_path_factory.mktemp("mc")
    return load_sweep(
        write_sweep(
            folder,
            set=LONGER,
            grid={"noise.sigma": [2e-5, 4e-5]},
            seeds=3,
            seed=7,
            random={"plant.kxy": {"dist": "normal", "rel_std": 0.01}},
        )
    )


@pytest.fixture(scope="module")
def inline_result(mc_sweep, tmp_path_factory):
    out = tmp_path_factory.mktemp("inline")
    return out, run_sweep(mc_sweep, out, workers=1)


def test_outputs_written(mc_sweep, inline_result):
    out, res = inline_result
    assert all(
        (out / name).is_file()
        for name in (MANIFEST, SUMMARY_CSV, SUMMARY_H5, AGGREGATES_JSON, AGGREGATES_CSV)
    )
    assert all(is_complete(out / r.file) for r in mc_sweep.runs)
    rows = list(csv.DictReader((out / SUMMARY_CSV).read_text().splitlines()))
    assert len(rows) == 6
    assert {
        "run",
        "point",
        "seed",
        "status",
        "noise.sigma",
        "plant.kxy",
        "angle_error_std_deg",
        "param_rel_error.m",
        "converged",
    } <= set(rows[0])
    assert float(rows[4]["angle_error_std_deg"]) == res.runs[4]["metrics"]["angle_error_std_deg"]
    with h5py.File(out / SUMMARY_H5, "r") as f:
        assert list(f["seed"][()]) == [r.seed for r in mc_sweep.runs]
        assert list(f["status"].asstr()[()]) == [r["status"] for r in res.runs]
        np.testing.assert_array_equal(
            f["angle_error_std_deg"][()], [r["metrics"]["angle_error_std_deg"] for r in res.runs]
        )
    agg = json.loads((out / AGGREGATES_JSON).read_text())["points"]
    assert [p["overrides"] for p in agg] == [{"noise.sigma": 2e-5}, {"noise.sigma": 4e-5}]
    values = [r["metrics"]["angle_error_std_deg"] for r in res.runs[3:] if r["status"] == "ok"]
    assert agg[1]["metrics"]["angle_error_std_deg"]["median"] == float(np.median(values))
    assert agg[1]["runs"] == 3
    conv = sum(r["status"] == "ok" and r["metrics"]["converged"] for r in res.runs[3:])
    assert agg[1]["success_rate"] == conv / 3
    rows = list(csv.DictReader((out / AGGREGATES_CSV).read_text().splitlines()))
    assert len(rows) == 2 and "angle_error_std_deg.p95" in rows[0]
    assert json.loads((out / MANIFEST).read_text())["runs"][5]["seed"] == mc_sweep.runs[5].seed


def test_summary_h5_reads_with_xarray(inline_result):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    out, res = inline_result
    with xr.open_dataset(out / SUMMARY_H5, engine="h5netcdf") as ds:
        assert ds.sizes["run"] == 6
        assert float(ds["param_rel_error.m"][2]) == res.runs[2]["metrics"]["param_rel_error"]["m"]


def test_two_workers_and_dask_localcluster_are_bit_identical(mc_sweep, inline_result, tmp_path):
    pytest.importorskip("distributed")
    _, one = inline_result
    two = run_sweep(mc_sweep, tmp_path / "two", workers=2)
    dask = run_sweep(mc_sweep, tmp_path / "dask", workers=2, scheduler="local")
    assert two.summary["executor"] == "processes" and dask.summary["executor"] == "dask:local"
    ref = [stable(r["metrics"]) for r in one.runs]
    for label, res in (("2 processes", two), ("Dask LocalCluster", dask)):
        got = [stable(r["metrics"]) for r in res.runs]
        diff = [(i, k, a[k], b[k]) for i, (a, b) in enumerate(zip(ref, got)) for k in a if a[k] != b[k]]
        # Round-off that depends on the process (e.g. a reduction handed to multi-threaded
        # BLAS, whose thread count Dask's workers set to 1) shows up here.
        assert not diff, f"{label} differs from 1 worker in {len(diff)} values, e.g. {diff[0]}"
    for r in dask.runs:  # each worker wrote its own complete file
        assert stable(read_metrics(tmp_path / "dask" / r["file"])) == ref[r["run"]]


def test_identical_runs_are_not_merged_by_a_dask_scheduler_at_an_address(tmp_path):
    distributed = pytest.importorskip("distributed")
    # Two grid points that resolve to the same scenario and seed: two tasks, two files.
    sw = load_sweep(write_sweep(tmp_path, grid={"noise.sigma": [2e-5, 2e-5]}))
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=2, processes=True, dashboard_address=":0"
    ) as cluster:
        res = run_sweep(sw, tmp_path / "out", scheduler=cluster.scheduler_address)
    assert res.summary["executor"] == f"dask:{cluster.scheduler_address}"
    assert len(res.runs) == 2 and all(r["status"] != "error" for r in res.runs)
    assert all(is_complete(tmp_path / "out" / r.file) for r in sw.runs)
    assert stable(res.runs[0]["metrics"]) == stable(res.runs[1]["metrics"])


def test_diverged_run_is_recorded_not_fatal(tmp_path):
    sw = load_sweep(write_sweep(tmp_path, grid={"simulation.runaway_m": [1e-3, 5e-7]}, seeds=2))
    res = run_sweep(sw, tmp_path / "out", workers=2)
    assert [r["status"] for r in res.runs][2:] == ["diverged", "diverged"]
    assert res.summary["diverged"] >= 2 and res.summary["errors"] == 0
    bad = res.points[1]
    assert bad["diverged"] == 2 and bad["success_rate"] == 0.0
    assert bad["metrics"]["angle_error_std_deg"]["n"] == 0  # statistics over runs that held
    assert read_metrics(tmp_path / "out" / res.runs[3]["file"])["status"] == "diverged"


def test_a_failing_task_is_an_error_record(tmp_path):
    res = execute({"index": 4, "scenario": {"plant": {"m": -1.0}}, "path": str(tmp_path / "x.h5")})
    assert res["index"] == 4 and res["status"] == "error" and res["metrics"] is None
    assert "plant.m" in res["error"] and not (tmp_path / "x.h5").exists()


# ---------------------------------------------------------------------------- resume


def test_resume_redoes_only_missing_partial_and_stale_runs(mc_sweep, inline_result, tmp_path):
    import shutil

    src, first = inline_result
    out = tmp_path / "copy"
    shutil.copytree(src, out)
    runs = out / "runs"
    (runs / "p0-s1.h5").unlink()  # never written
    (runs / ".p0-s1.h5.tmp-99999").write_bytes(b"\x89HDF partial")  # a killed writer's leftover
    with h5py.File(runs / "p1-s0.h5", "a") as f:  # looks like a run file, but not complete
        f.attrs["complete"] = 0
    with h5py.File(runs / "p1-s2.h5", "a") as f:  # complete, but of another scenario
        f.attrs["scenario_sha256"] = "0" * 64
    done = []
    res = run_sweep(
        mc_sweep,
        out,
        workers=1,
        resume=True,
        on_result=lambda rec, i, n: done.append((rec["file"], rec["resumed"])),
    )
    redone = sorted(f for f, resumed in done if not resumed)
    assert redone == ["runs/p0-s1.h5", "runs/p1-s0.h5", "runs/p1-s2.h5"]
    assert res.summary["resumed"] == 3
    assert not list(runs.glob(".*tmp*"))
    assert [stable(r["metrics"]) for r in res.runs] == [stable(r["metrics"]) for r in first.runs]


def test_interrupted_sweep_keeps_finished_runs(mc_sweep, tmp_path):
    out = tmp_path / "out"

    def stop_after_two(rec, done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(mc_sweep, out, workers=1, on_result=stop_after_two)
    files = sorted(p.name for p in (out / "runs").iterdir())
    # The two reported runs, perhaps one more that finished meanwhile; nothing partial.
    assert files[:2] == ["p0-s0.h5", "p0-s1.h5"] and len(files) <= 3
    assert all(is_complete(out / "runs" / f) for f in files)
    assert not (out / SUMMARY_CSV).exists()
    done = []
    run_sweep(mc_sweep, out, workers=2, resume=True, on_result=lambda rec, i, n: done.append(rec["resumed"]))
    assert done.count(True) == len(files) and done.count(False) == 6 - len(files)


def test_ctrl_c_of_the_command_then_resume(tmp_path):
    """A real `gyro sweep` on two worker processes, interrupted as a terminal would."""
    sw = write_sweep(tmp_path, set={"simulation.duration": 1.0}, seeds=6)
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-P",  # not the source folder (no compiled kernel) ahead of the installed package
            "-c",
            "from gyrocli.cli.main import app; app()",
            "sweep",
            str(sw),
            "-o",
            str(out),
            "--workers",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not list((out / "runs").glob("p*.h5")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGINT)  # the whole process group, as Ctrl-C does
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, err)
    assert "--resume" in err and "Traceback" not in err
    kept = list((out / "runs").glob("p*.h5"))
    assert kept and all(is_complete(p) for p in kept)
    assert not list((out / "runs").glob(".*"))  # no temporary file left behind
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(out), "--resume", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)["summary"]
    assert summary["resumed"] >= len(kept) and summary["ok"] + summary["diverged"] == 6


# ---------------------------------------------------------------------------- CLI


def test_cli_json_is_one_object_with_run_metrics_keys(tmp_path):
    sw = write_sweep(tmp_path, grid={"noise.sigma": [2e-5, 3e-5]}, seeds=2)
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(tmp_path / "o"), "--json", "--workers", "1"])
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)
    assert set(data) == {"runs", "summary"} and len(data["runs"]) == 4
    sets = [arg for k, v in SHORT.items() for arg in ("--set", f"{k}={json.dumps(v)}")]
    one = CliRunner().invoke(app, ["run", str(PAPER), "--json", "-o", str(tmp_path / "r.h5"), *sets])
    assert one.exit_code == 0, one.output
    keys = set(json.loads(one.stdout))
    for rec in data["runs"]:
        assert {"seed", "overrides", "status", "metrics"} <= set(rec)
        assert set(rec["metrics"]) == keys
        assert Path(rec["metrics"]["output"]).is_file()
    assert data["runs"][3]["overrides"] == {"noise.sigma": 3e-5}
    s = data["summary"]
    assert s["runs"] == 4 and s["ok"] + s["diverged"] == 4 and len(s["points"]) == 2
    assert "per grid point" not in r.stdout  # the table is only for humans


def test_cli_table_and_default_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sw = write_sweep(tmp_path, name="tiny", seeds=2)
    r = CliRunner().invoke(app, ["sweep", str(sw), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "runs" / "tiny" / SUMMARY_CSV).is_file()
    assert "2 runs (" in r.stdout


@pytest.mark.parametrize("path", sorted(BAD.glob("*.yaml")), ids=lambda p: p.stem)
def test_bad_sweep_files_exit_2_with_one_line(path, tmp_path):
    expect = path.read_text().splitlines()[0].removeprefix("# expect:").strip()
    r = CliRunner().invoke(app, ["sweep", str(path), "-o", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], lines
    assert "Traceback" not in r.output
    with pytest.raises(ScenarioError):
        load_sweep(path)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--scheduler", "nowhere"], "--scheduler"),
        (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "--workers"),
    ],
)
def test_bad_sweep_options_exit_2(args, message, tmp_path):
    sw = write_sweep(tmp_path)
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(tmp_path / "o"), *args])
    assert r.exit_code == 2 and message in r.stderr


def test_output_path_that_is_a_file_exit_2(tmp_path):
    sw = write_sweep(tmp_path)
    (tmp_path / "f").write_text("")
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(tmp_path / "f")])
    assert r.exit_code == 2 and "not a folder" in r.stderr


def test_shipped_sweeps_expand():
    sizes = {"sweep_paper_mc": 20, "sweep_convergence_range": 100, "sweep_noise": 50}
    for name, n in sizes.items():
        sw = load_sweep(ROOT / "configs" / f"{name}.yaml")
        assert len(sw.runs) == n, name
    levels = [
        p["observer.initial_error"]
        for p in load_sweep(ROOT / "configs" / "sweep_convergence_range.yaml").points
    ]
    assert levels[0] == 0.05 and levels[-1] == 0.5 and len(levels) == 10
    sig = [p["noise.sigma"] for p in load_sweep(ROOT / "configs" / "sweep_noise.yaml").points]
    assert sig[0] == 5e-6 and sig[-1] == 8e-5


@pytest.mark.parametrize("path", sorted((ROOT / "configs").glob("*.yaml")), ids=lambda p: p.stem)
def test_every_shipped_file_loads(path):
    # load_sweep resolves and validates every run of a sweep; a scenario validates alone; a
    # test plan of gyro characterize validates as a plan.
    if path.stem.startswith("sweep_"):
        assert load_sweep(path).runs
    elif path.stem.startswith("plan_"):
        from gyrocli.bench.plan import load_plan

        load_plan(path)
    else:
        load_scenario(path)


# ---------------------------------------------------------------------------- typed values, options, status


def test_grid_values_are_typed_by_the_scenario_model(tmp_path):
    # YAML 1.1 reads 5.0e3 (no sign in the exponent) as the string "5.0e3".
    text = yaml.safe_dump({"base": str(PAPER), "set": dict(SHORT)}, sort_keys=False)
    path = tmp_path / "typed.yaml"
    path.write_text(text + "grid:\n  observer.l31: [5.0e3, 1.0e+4]\n  observer.gain_law: [constant]\n")
    assert yaml.safe_load(path.read_text())["grid"]["observer.l31"][0] == "5.0e3"
    sw = load_sweep(path)
    assert [p["observer.l31"] for p in sw.points] == [5000.0, 10000.0]
    assert all(type(p["observer.l31"]) is float for p in sw.points)
    assert sw.runs[0].overrides["observer.l31"] == 5000.0
    out = tmp_path / "out"
    res = run_sweep(sw, out, workers=1)
    with h5py.File(out / SUMMARY_H5, "r") as f:
        assert f["observer.l31"].dtype == np.float64
        assert list(f["observer.l31"][()]) == [5000.0, 10000.0]
        assert f["observer.l31"].attrs["units"] == "1/s"
        assert "gain" in f["observer.l31"].attrs["long_name"]
        assert f["angle_error_std_deg"].attrs["units"] == "deg"
    rows = list(csv.DictReader((out / SUMMARY_CSV).read_text().splitlines()))
    assert [r["observer.l31"] for r in rows] == ["5000.0", "10000.0"]
    agg = json.loads((out / AGGREGATES_JSON).read_text())["points"]
    assert agg[0]["overrides"]["observer.l31"] == 5000.0
    assert res.points[1]["overrides"] == {"observer.l31": 10000.0, "observer.gain_law": "constant"}


def test_shipped_gain_sweep_has_numeric_grid_values():
    sw = load_sweep(ROOT / "configs" / "sweep_gains.yaml")
    assert all(isinstance(v, float) for p in sw.points for v in p.values())


def test_set_seeds_and_traces_on_the_command_line(tmp_path):
    sw = write_sweep(tmp_path, grid={"noise.sigma": [2e-5, 3e-5, 4e-5]}, seeds=5)
    out = tmp_path / "o"
    args = ["sweep", str(sw), "-o", str(out), "--set", "noise.sigma=1.5e-5", "--seeds", "2", "--traces"]
    r = CliRunner().invoke(app, [*args, "--json", "-j", "1"])
    assert r.exit_code == 0, r.output
    runs = json.loads(r.stdout)["runs"]
    assert len(runs) == 2 and all(rec["overrides"] == {} for rec in runs)  # the grid key is pinned
    with h5py.File(out / runs[0]["file"], "r") as f:
        assert "x" in f  # traces stored
        assert yaml.safe_load(f.attrs["scenario_yaml"])["noise"]["sigma"] == 1.5e-5
    assert load_sweep(sw, seeds=2).seeds == derive_seeds(0, 2)
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(out), "--seeds", "0"])
    assert r.exit_code == 2


def test_a_sweep_with_a_diverged_run_exits_3_unless_allowed(tmp_path):
    sw = write_sweep(tmp_path, grid={"simulation.runaway_m": [1e-3, 5e-7]})
    out = tmp_path / "o"
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(out), "-j", "1"])
    assert r.exit_code == 3, r.output
    assert "1 of 2 runs diverged" in r.stderr and "--allow-diverged" in r.stderr
    assert "1 diverged" in r.stdout
    r = CliRunner().invoke(app, ["sweep", str(sw), "-o", str(out), "-j", "1", "--allow-diverged", "--resume"])
    assert r.exit_code == 0, r.output


def test_help_ends_with_an_example():
    for command in ("sweep", "compare"):
        r = CliRunner().invoke(app, [command, "--help"])
        assert r.exit_code == 0
        tail = " ".join(r.stdout.split()).rpartition("╯")[2].strip()  # after the last options box
        assert tail.startswith("Examples: gyro " + command), tail


def test_sweep_files_record_provenance(inline_result):
    out, res = inline_result
    man = json.loads((out / MANIFEST).read_text())
    keys = {"gyrocli_version", "git_commit", "python", "numpy", "scipy", "h5py", "platform"}
    assert keys <= set(man["provenance"]) and len(man["digest"]) == 64
    with h5py.File(out / SUMMARY_H5, "r") as f:
        assert keys <= set(json.loads(f.attrs["provenance"])) and f.attrs["sweep_digest"] == man["digest"]
    assert res.summary["provenance"] == man["provenance"]
