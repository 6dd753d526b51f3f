"""The HDF5 file: readable by h5py and xarray, written atomically, read back faithfully."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from conftest import short_scenario

from gyrocli.pipeline.simulate import run
from gyrocli.scenario import ScenarioError
from gyrocli.storage import runfile as store


@pytest.fixture(scope="module")
def result():
    return run(short_scenario())


def test_h5py_layout(result, tmp_path):
    path = store.write_run(tmp_path / "r.h5", result)
    with h5py.File(path, "r") as f:
        assert f.attrs["schema_version"] == store.SCHEMA_VERSION
        assert f.attrs["complete"] == 1
        assert len(f.attrs["scenario_sha256"]) == 64
        assert "plant:" in f.attrs["scenario_yaml"]
        assert json.loads(f.attrs["library_versions"])["h5py"] == h5py.__version__
        assert f["time"].attrs["units"] == "s"
        for name in ("x", "x_hat", "omega_hat", "ux", "phi", "angle_measured", "angle_true"):
            ds = f[name]
            assert ds.shape == f["time"].shape
            assert ds.attrs["units"] and ds.attrs["long_name"]
            assert ds.dims[0][0] == f["time"]
        assert f["metrics"].attrs["param_rel_error.m"] == pytest.approx(
            result.metrics["param_rel_error"]["m"]
        )
    assert store.is_complete(path)


ATTRIBUTE_VALUES = {
    "text": "a scenario: with UTF-8, \u03a9 = 100 deg/s",
    "empty": "",
    "python_int": 7,
    "big_int": 2**40,
    "python_bool": True,
    "python_float": 0.1,
    "nan": float("nan"),
    "np_float64": np.float64(-2.5e-300),
    "np_int64": np.int64(-3),
    "np_int32": np.int32(5),
    "np_float32": np.float32(1.5),
    "a_list": [1.0, 2.0],  # not a scalar: left to h5py's attribute manager
}


def test_fast_attributes_are_stored_as_h5py_stores_them(tmp_path):
    # The run file's writer bypasses h5py's attribute manager: each attribute must still get
    # the HDF5 type, shape and value that ``attrs[name] = value`` gives it.
    with h5py.File(tmp_path / "both.h5", "w", track_order=True) as f:
        fast, plain = f.create_group("fast", track_order=True), f.create_group("plain", track_order=True)
        store._add_attrs(fast, ATTRIBUTE_VALUES)
        for name, value in ATTRIBUTE_VALUES.items():
            plain.attrs[name] = value
    with h5py.File(tmp_path / "both.h5") as f:
        fast, plain = f["fast"].attrs, f["plain"].attrs
        assert list(fast) == list(plain) == list(ATTRIBUTE_VALUES)
        for name in ATTRIBUTE_VALUES:
            assert fast.get_id(name).get_type() == plain.get_id(name).get_type(), name
            assert fast.get_id(name).shape == plain.get_id(name).shape, name
            a, b = fast[name], plain[name]
            assert type(a) is type(b), name
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("value", ["a\0b", "\ud800", 2**64], ids=["nul", "surrogate", "int-over-64-bits"])
def test_fast_attributes_refuse_as_h5py_refuses(tmp_path, value):
    # A value HDF5 cannot take raises what the attribute manager raises and leaves no
    # attribute behind, also after a str has been written (numpy finds their dtypes equal).
    with h5py.File(tmp_path / "refused.h5", "w") as f:
        fast, plain = f.create_group("fast"), f.create_group("plain")
        store._add_attrs(fast, {"before": "text"})
        with pytest.raises(Exception) as plain_error:
            plain.attrs["x"] = value
        with pytest.raises(Exception) as fast_error:
            store._add_attrs(fast, {"x": value})
        assert type(fast_error.value) is type(plain_error.value)
        assert "x" not in fast.attrs and "x" not in plain.attrs


def test_xarray_opens_it(result, tmp_path):
    xr = pytest.importorskip("xarray")
    pytest.importorskip("h5netcdf")
    path = store.write_run(tmp_path / "r.h5", result)
    with xr.open_dataset(path, engine="h5netcdf") as ds:
        assert "time" in ds.coords
        assert ds["x_hat"].dims == ("time",)
        assert ds["vx"].attrs["units"] == "m/s"
        np.testing.assert_array_equal(ds["x"].values, result.traces["x"])


def test_read_back_same_objects(result, tmp_path):
    path = store.write_run(tmp_path / "r.h5", result)
    back = store.read_run(path)
    assert back.scenario == result.scenario
    assert back.metrics == json.loads(json.dumps(result.metrics))
    np.testing.assert_array_equal(back.traces["vy_hat"], result.traces["vyh"])
    np.testing.assert_array_equal(back.time, result.time)
    with pytest.raises(ScenarioError, match="no signal"):
        store.read_run(path, signals=("nonexistent",))


def test_interrupted_write_leaves_nothing(result, tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(store, "flatten", boom)
    with pytest.raises(KeyboardInterrupt):
        store.write_run(tmp_path / "r.h5", result)
    assert list(tmp_path.iterdir()) == []


def test_incomplete_file_is_not_a_run(tmp_path):
    path = tmp_path / "half.h5"
    with h5py.File(path, "w") as f:
        f.attrs["complete"] = 0
    assert not store.is_complete(path)
    with pytest.raises(ScenarioError, match="not a complete"):
        store.read_run(path)
    (tmp_path / "junk.h5").write_text("not hdf5")
    assert not store.is_complete(tmp_path / "junk.h5")


def test_traces_off_and_decimated(tmp_path):
    res = run(short_scenario(**{"output.decimate": 10}))
    assert res.time.size == 1000
    np.testing.assert_allclose(np.diff(res.time), 10 / 200e3)
    off = run(short_scenario(**{"output.traces": False}))
    assert off.time.size == 0 and off.metrics["angle_error_std_deg"] == res.metrics["angle_error_std_deg"]
    path = store.write_run(tmp_path / "off.h5", off)
    assert store.read_metrics(path)["steps"] == 10_000


def test_run_file_records_provenance(result, tmp_path):
    import platform

    import scipy

    from gyrocli.storage.provenance import provenance

    path = store.write_run(tmp_path / "r.h5", result)
    with h5py.File(path, "r") as f:
        prov = json.loads(f.attrs["provenance"])
        assert f.attrs["git_commit"] == prov["git_commit"]
        assert len(f.attrs["metrics_sha256"]) == 64
    assert prov == provenance()
    assert prov["python"] == platform.python_version() and prov["scipy"] == scipy.__version__
    assert prov["numpy"] == np.__version__ and prov["h5py"] == h5py.__version__
    assert prov["platform"] == platform.platform()
    assert prov["git_commit"] == "unknown" or len(prov["git_commit"]) == 40


def test_git_commit_read_from_a_checkout_without_git(tmp_path):
    from gyrocli.storage.provenance import git_commit

    sha = "0123456789abcdef0123456789abcdef01234567"
    repo = tmp_path / "repo"
    (repo / "gyrocli").mkdir(parents=True)
    assert git_commit(repo / "gyrocli") == "unknown"  # an installed package: no .git
    (repo / ".git" / "refs" / "heads").mkdir(parents=True)
    (repo / ".git" / "HEAD").write_text("ref: refs/heads/main\n")
    (repo / ".git" / "packed-refs").write_text(f"# pack-refs\n{sha} refs/heads/main\n")
    assert git_commit(repo / "gyrocli") == sha  # packed ref
    (repo / ".git" / "refs" / "heads" / "main").write_text(sha[::-1] + "\n")
    assert git_commit(repo / "gyrocli") == sha[::-1]  # loose ref wins
    wt = tmp_path / "wt"  # a worktree: .git is a file, refs live in the common folder
    (wt / "gyrocli").mkdir(parents=True)
    gitdir = repo / ".git" / "worktrees" / "wt"
    gitdir.mkdir(parents=True)
    (gitdir / "HEAD").write_text("ref: refs/heads/main\n")
    (gitdir / "commondir").write_text("../..\n")
    (wt / ".git").write_text(f"gitdir: {gitdir}\n")
    assert git_commit(wt / "gyrocli") == sha[::-1]
    (gitdir / "HEAD").write_text(sha + "\n")  # detached
    assert git_commit(wt / "gyrocli") == sha
