"""The HDF5 layout of a run file, in one place: a writer and a reader that mirror each other.

Layout (schema 2):

- root attributes: ``schema_version``, ``gyrocli_version``, ``git_commit``, ``provenance``
  (JSON: :func:`~gyrocli.storage.provenance.provenance`), ``scenario_yaml``,
  ``scenario_sha256``, ``seed``, ``created`` (ISO 8601), ``library_versions`` (JSON),
  ``status``, ``complete`` (1 once everything is written), ``metrics_json`` and
  ``metrics_sha256`` (its checksum: a changed digit is caught);
- ``time``: a dimension scale (s); every trace is its own 1-D dataset over it with ``units``
  and ``long_name``, so ``xarray.open_dataset(path, engine="h5netcdf")`` reads the file.
  Every dataset carries the CRC-32 of its values (``crc32``), checked by every reader;
- ``metrics``: a group whose attributes are the flattened metrics (``param_rel_error.m``).

Files are written atomically (:mod:`gyrocli.storage.atomic`), so an interrupted run never
leaves a file that looks complete. Every reader turns a damaged file into one line naming
the file and what is wrong (:class:`DamagedRunFile`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import h5py
import numpy as np

from .. import __version__
from ..analysis.attribution import TERMS as ATTRIBUTION_TERMS
from ..analysis.metrics import flatten
from ..scenario import Scenario, ScenarioError, build_scenario, scenario_yaml
from .atomic import atomic_path
from .provenance import provenance

SCHEMA_VERSION = 2
# Attributes without which a file is not a run file.
REQUIRED = ("scenario_yaml", "seed", "status", "metrics_json")

# name -> (group of output.signals, trace column or derived name, units, long name)
SIGNALS: dict[str, tuple[str, str, str, str]] = {
    "x": ("states", "x", "m", "true position x"),
    "y": ("states", "y", "m", "true position y"),
    "vx": ("states", "vx", "m/s", "true velocity x"),
    "vy": ("states", "vy", "m/s", "true velocity y"),
    "omega": ("states", "omega", "rad/s", "true angular rate"),
    "x_hat": ("estimates", "xh", "m", "estimated position x"),
    "y_hat": ("estimates", "yh", "m", "estimated position y"),
    "vx_hat": ("estimates", "vxh", "m/s", "estimated velocity x"),
    "vy_hat": ("estimates", "vyh", "m/s", "estimated velocity y"),
    "omega_hat": ("parameters", "th_omega", "rad/s", "estimated angular rate"),
    "kxx_m_hat": ("parameters", "th_kxx_m", "s-2", "estimated kxx/m"),
    "kyy_m_hat": ("parameters", "th_kyy_m", "s-2", "estimated kyy/m"),
    "kxy_m_hat": ("parameters", "th_kxy_m", "s-2", "estimated kxy/m"),
    "dxx_m_hat": ("parameters", "th_dxx_m", "s-1", "estimated dxx/m"),
    "dyy_m_hat": ("parameters", "th_dyy_m", "s-1", "estimated dyy/m"),
    "dxy_m_hat": ("parameters", "th_dxy_m", "s-1", "estimated dxy/m"),
    "inv_m_hat": ("parameters", "th_inv_m", "kg-1", "estimated 1/m"),
    "ux": ("control", "ux", "N", "control force x"),
    "uy": ("control", "uy", "N", "control force y"),
    "zx": ("measurement", "zx", "m/s", "measured x (velocity, or position in m)"),
    "zy": ("measurement", "zy", "m/s", "measured y (velocity, or position in m)"),
    "phi": (
        "angle",
        "phi",
        "deg",
        "orbit inclination from the estimates, eq. 11, unwrapped, "
        "plus the turn the virtual carousel was commanded to give",
    ),
    "angle_measured": ("angle", "angle_measured", "deg", "rotation angle -LPF(phi), offset removed"),
    "angle_true": ("angle", "angle_true", "deg", "true rotation angle, integral of the rate"),
    "angle_rate_integrated": ("angle", "angle_rate_integrated", "deg", "integral of the estimated rate"),
    # metrics.attribution only: the scored error at the measurement's time and its exact parts.
    "angle_error": ("angle", "angle_error", "deg", "measured angle minus the true angle one lag earlier"),
}
# controller.kind whole_angle, energy_mode_tuning: the position readings and the loops' variables.
SIGNALS.update(
    {
        "zx_pos": ("measurement", "zx_pos", "m", "measured position x (noise.measurement: both)"),
        "zy_pos": ("measurement", "zy_pos", "m", "measured position y (noise.measurement: both)"),
        "e2": ("angle", "e2", "m2", "averaged variable E2 = a^2 + q^2 of the readings"),
        "q": ("angle", "q", "m2", "averaged variable Q = 2 a q (quadrature) of the readings"),
        "r": ("angle", "r", "m2", "averaged variable R = (a^2 - q^2) cos 2 theta of the readings"),
        "s": ("angle", "s", "m2", "averaged variable S = (a^2 - q^2) sin 2 theta of the readings"),
        "int_e": ("control", "int_e", "s", "integral of the amplitude loop's error E2/E0 - 1"),
        "int_q": ("control", "int_q", "s", "integral of the quadrature loop's error Q/E0"),
        "k1_hat": ("parameters", "k1_hat", "s-2", "mode tuning: (kxx - kyy) / 2m estimate"),
        "k2_hat": ("parameters", "k2_hat", "s-2", "mode tuning: kxy / m estimate"),
        "e_filtered": ("control", "e_filtered", "1", "amplitude error, low-passed (loop_filter_hz)"),
        "q_filtered": ("control", "q_filtered", "1", "quadrature error, low-passed (loop_filter_hz)"),
    }
)
SIGNALS.update(
    {
        f"angle_error_{term}": ("angle", f"angle_error_{term}", "deg", f"part of angle_error: {term}")
        for term in ATTRIBUTION_TERMS
    }
)


def library_versions() -> dict[str, str]:
    """The library versions of :func:`~gyrocli.storage.provenance.provenance` (kept for old readers)."""
    keys = ("python", "numpy", "scipy", "h5py", "hdf5", "pydantic")
    return {k: provenance()[k] for k in keys}


def metrics_digest(metrics_json: str) -> str:
    """The checksum stored beside ``metrics_json``: SHA-256 of its UTF-8 text."""
    return hashlib.sha256(metrics_json.encode()).hexdigest()


def _attr(value):
    """HDF5 attributes cannot be None; NaN stands for a metric that is undefined."""
    if value is None:
        return np.nan
    if isinstance(value, bool):
        return int(value)
    return value


_SCALAR = h5py.h5s.create(h5py.h5s.SCALAR)
_TEXT = h5py.string_dtype()  # what h5py stores a str as: variable-length UTF-8


def _add_attrs(obj: h5py.HLObject, values: dict) -> None:
    """Create the attributes ``values`` (names new to ``obj``) with the HDF5 type, shape and
    value that ``obj.attrs[name] = value`` gives a str or a numeric scalar, at about half the
    cost: h5py's attribute manager looks the name up, converts the value and builds its HDF5
    types again for each (~0.1 ms, 44 times a metrics-only run file). Any other value (and a
    number numpy cannot hold in 64 bits) goes through the attribute manager; an attribute
    whose value cannot be written is removed, as the manager does."""
    for name, value in values.items():
        data = None
        if isinstance(value, str):
            data = np.array(value, dtype=_TEXT)
        elif isinstance(value, int | float | np.integer | np.floating):
            data = np.asarray(value)
            if data.dtype.kind not in "biuf":
                data = None
        if data is None:
            obj.attrs[name] = value
            continue
        stored, in_memory = _types(data.dtype.kind == "O", data.dtype)
        key = name.encode()
        attr = h5py.h5a.create(obj.id, key, stored, _SCALAR)
        try:
            attr.write(data, mtype=in_memory)
        except BaseException:
            attr.close()
            h5py.h5a.delete(obj.id, key)
            raise
        attr.close()


@functools.cache
def _types(text: bool, dtype: np.dtype) -> tuple:
    """The HDF5 types h5py's ``attrs.create`` makes for ``dtype``: stored and in memory.
    ``text`` keys the cache apart: numpy finds the string dtype equal to plain object."""
    return h5py.h5t.py_create(dtype, logical=True), h5py.h5t.py_create(dtype)


def write_run(
    path: str | Path, result, seed: int | None = None, commit_check: Callable[[], None] | None = None
) -> Path:
    """Write a RunResult atomically (:func:`~gyrocli.storage.atomic.atomic_path`).

    Parameters
    ----------
    path : str or Path
        The run file (a symlink is written through; a device or folder is refused).
    result : RunResult
        From :func:`gyrocli.pipeline.simulate.run`.
    seed : int, optional
        The seed recorded (default the scenario's).
    commit_check : callable, optional
        Called just before the file is renamed into place; raising discards it.

    Returns
    -------
    Path
    """
    path = Path(path)
    with atomic_path(path, commit_check) as tmp, h5py.File(tmp, "w", track_order=True) as f:
        _write_header(f, result, seed)
        _write_traces(f, result)
        metrics_json = json.dumps(result.metrics)
        mg = f.create_group("metrics")
        _add_attrs(mg, {key: _attr(value) for key, value in flatten(result.metrics).items()})
        _add_attrs(f, {"metrics_json": metrics_json, "metrics_sha256": metrics_digest(metrics_json)})
        f.attrs["complete"] = 1
    return path


def _write_header(f: h5py.File, result, seed: int | None) -> None:
    sc: Scenario = result.scenario
    text = scenario_yaml(sc)
    header = {
        "schema_version": SCHEMA_VERSION,
        "gyrocli_version": __version__,
        "scenario_yaml": text,
        "scenario_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "seed": sc.seed if seed is None else seed,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "provenance": json.dumps(provenance()),
        "git_commit": provenance()["git_commit"],
        "library_versions": json.dumps(library_versions()),
        "status": result.status,
        "complete": 0,
    }
    _add_attrs(f, header)


def _crc32(data: np.ndarray) -> int:
    return zlib.crc32(np.ascontiguousarray(data).data)


def _dataset(f: h5py.Group, name: str, data, comp: str | None) -> h5py.Dataset:
    """A dataset with the CRC-32 of its values (``crc32``), so damaged bytes are caught on read.

    A CRC over the values costs ~1 ms per MB on write and read, a fraction of HDF5's own
    Fletcher-32 filter, which also forces chunked storage.
    """
    data = np.asarray(data)
    ds = f.create_dataset(name, data=data, compression=comp, shuffle=comp is not None)
    ds.attrs["crc32"] = _crc32(np.asarray(data, dtype=ds.dtype))
    return ds


def _read_dataset(ds: h5py.Dataset, path: Path) -> np.ndarray:
    """A dataset's values, checked against the CRC-32 stored with them."""
    data = ds[()]
    stored = ds.attrs.get("crc32")
    if stored is not None and int(stored) != _crc32(data):
        raise DamagedRunFile(f"{path}: damaged run file (dataset {ds.name.lstrip('/')!r} fails its checksum)")
    return data


def _write_traces(f: h5py.File, result) -> None:
    sc: Scenario = result.scenario
    comp = None if sc.output.compression == "none" else sc.output.compression
    tds = _dataset(f, "time", result.time, None)
    tds.attrs["units"] = "s"
    tds.attrs["long_name"] = "time"
    tds.make_scale("time")
    wanted = set(sc.output.signals)
    for name, (group, column, units, long_name) in SIGNALS.items():
        if group not in wanted or column not in result.traces:
            continue
        ds = _dataset(f, name, result.traces[column], comp)
        ds.attrs["units"] = units
        ds.attrs["long_name"] = long_name
        ds.dims[0].attach_scale(tds)
    for k in ("m", "kxx", "kyy", "kxy", "dxx", "dyy", "dxy"):
        if f"true_{k}" in result.traces and "parameters" in wanted:
            ds = _dataset(f, f"true_{k}", result.traces[f"true_{k}"], comp)
            ds.attrs["units"] = "SI"
            ds.attrs["long_name"] = f"true {k} (changed by events or drift)"
            ds.dims[0].attach_scale(tds)
    curves = getattr(result, "extras", {}).get("allan", {})
    if curves:
        ag = f.create_group("allan")
        ag.attrs["rate_hz"] = curves["rate_hz"]
        for name in ("angle", "rate"):
            if name in curves:
                g = ag.create_group(name)
                for key in ("tau_s", "adev", "err", "n"):
                    g.create_dataset(key, data=np.asarray(curves[name][key]))
                g["adev"].attrs["units"] = "deg/s"


@dataclass
class RunFile:
    """A run file read back: the scenario, status, metrics and traces (as numpy arrays)."""

    path: Path
    scenario: Scenario
    status: str
    seed: int
    metrics: dict
    time: np.ndarray
    traces: dict[str, np.ndarray]
    attrs: dict
    extras: dict = field(default_factory=dict)


class DamagedRunFile(ScenarioError):
    """A run file that cannot be trusted: not HDF5, incomplete, or damaged inside."""


def _one_line(exc: BaseException) -> str:
    """An exception as one short line (HDF5's messages carry newlines and stacks)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def _metrics_of(f: h5py.File, path: Path) -> dict:
    """The metrics of an open run file, checked against their stored checksum."""
    text = f.attrs["metrics_json"]
    text = text.decode() if isinstance(text, bytes) else str(text)
    stored = f.attrs.get("metrics_sha256")
    if stored is not None and str(stored) != metrics_digest(text):
        raise DamagedRunFile(
            f"{path}: damaged run file (metrics_json does not match its checksum metrics_sha256)"
        )
    try:
        metrics = json.loads(text)
    except ValueError as exc:
        raise DamagedRunFile(
            f"{path}: damaged run file (metrics_json is not JSON: {_one_line(exc)})"
        ) from None
    if not isinstance(metrics, dict):
        raise DamagedRunFile(f"{path}: damaged run file (metrics_json is not a mapping)")
    return metrics


def verify_run_file(path: str | Path, scenario_sha256: str | None = None) -> dict:
    """Check a whole run file without rebuilding its scenario; return its metrics.

    Parameters
    ----------
    path : str or Path
    scenario_sha256 : str, optional
        The scenario it must hold (:meth:`RunSpec.sha256`).

    Returns
    -------
    dict
        The metrics.

    Raises
    ------
    ScenarioError
        Not a complete run file; an attribute missing or unparsable; the stored scenario
        text or metrics not matching their checksums; another scenario than asked; a
        dataset that fails its CRC-32 or is shorter than ``time``.
    """
    path = Path(path)
    with _open(path) as f:
        try:
            metrics = _metrics_of(f, path)
            stored = _scenario_text(f, path)[1]
            if scenario_sha256 is not None and stored != scenario_sha256:
                raise ScenarioError(f"{path}: holds another scenario")
            int(f.attrs["seed"])
            n = f["time"].shape[0] if "time" in f else 0
            for name, obj in f.items():
                if isinstance(obj, h5py.Dataset):
                    data = _read_dataset(obj, path)
                    if data.shape[:1] != (n,):  # every dataset at the root is a trace over time
                        raise DamagedRunFile(
                            f"{path}: damaged run file (trace {name!r} holds {len(data)} samples, time {n})"
                        )
        except ScenarioError:
            raise
        except (OSError, KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise DamagedRunFile(f"{path}: damaged run file ({_one_line(exc)})") from None
    return metrics


def resume_problem(path: str | Path, scenario_sha256: str | None = None) -> str | None:
    """Why a run file cannot be reused by ``gyro sweep --resume``, or None if it can.

    Parameters
    ----------
    path : str or Path
    scenario_sha256 : str, optional
        The scenario it must hold (:meth:`RunSpec.sha256`).

    Returns
    -------
    str or None
        None for a complete file of this scenario that passes :func:`verify_run_file`; else
        the reason (missing, incomplete, another scenario, no checksum, damaged).
    """
    try:
        with _open(path) as f:
            if "metrics_sha256" not in f.attrs:
                return "written without a metrics checksum"
        verify_run_file(path, scenario_sha256)
    except ScenarioError as exc:
        return str(exc)
    return None


def is_complete(path: str | Path) -> bool:
    """True for a run file whose writer finished and whose metrics match their checksum."""
    try:
        with _open(path) as f:
            _metrics_of(f, Path(path))
    except ScenarioError:
        return False
    return True


def read_metrics(path: str | Path, verify: bool = False) -> dict:
    """The metrics of a run file, checksum checked.

    Parameters
    ----------
    path : str or Path
    verify : bool
        Also check every trace and attribute (:func:`verify_run_file`), so damage anywhere in the
        file is an error, not only damage to the metrics. Default: the metrics only (cheap).
    """
    if verify:
        return verify_run_file(path)
    path = Path(path)
    with _open(path) as f:
        return _metrics_of(f, path)


def _touch(name: str, obj) -> None:
    list(obj.attrs)


def _open(path: str | Path) -> h5py.File:
    path = Path(path)
    if not path.is_file():
        raise DamagedRunFile(f"{path}: no such run file")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DamagedRunFile(f"{path}: not a readable HDF5 run file ({_one_line(exc)})") from None
    try:
        missing = [k for k in REQUIRED if k not in f.attrs]
        complete = int(f.attrs.get("complete", 0)) == 1
        f.visititems(_touch)  # every object header read: damaged metadata is caught here, in one line
    except (OSError, KeyError, TypeError, ValueError, RuntimeError) as exc:
        f.close()
        raise DamagedRunFile(f"{path}: damaged run file ({_one_line(exc)})") from None
    if not complete or missing == ["metrics_json"]:
        f.close()
        raise DamagedRunFile(f"{path}: not a complete gyrocli run file")
    if missing:
        f.close()
        raise DamagedRunFile(f"{path}: damaged run file (no {', '.join(missing)} attribute)")
    return f


def read_run(path: str | Path, signals: tuple[str, ...] | None = None) -> RunFile:
    """Read a run file back into numpy arrays (all traces, or only ``signals``).

    Raises
    ------
    ScenarioError
        One line naming the file and what is wrong: not HDF5, incomplete, a missing or
        unparsable attribute, a trace shorter than ``time``, bytes that fail their checksum.
    """
    path = Path(path)
    with _open(path) as f:
        try:
            return _read_open(f, path, signals)
        except ScenarioError:
            raise
        except (OSError, KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise DamagedRunFile(f"{path}: damaged run file ({_one_line(exc)})") from None


def _scenario_text(f: h5py.File, path: Path) -> tuple[str, str]:
    """The stored scenario YAML and its SHA-256, checked against each other."""
    text = str(f.attrs["scenario_yaml"])
    stored = str(f.attrs.get("scenario_sha256", ""))
    if stored and hashlib.sha256(text.encode()).hexdigest() != stored:
        raise DamagedRunFile(f"{path}: damaged run file (scenario_yaml does not match scenario_sha256)")
    return text, stored


def _scenario_of(f: h5py.File, path: Path) -> Scenario:
    import yaml

    text, _ = _scenario_text(f, path)
    try:
        raw = yaml.safe_load(text)
    except yaml.YAMLError:
        raise DamagedRunFile(f"{path}: damaged run file (scenario_yaml is not YAML)") from None
    if not isinstance(raw, dict):
        raise DamagedRunFile(f"{path}: damaged run file (scenario_yaml is not a mapping)")
    try:
        return build_scenario(raw, f"{path}: scenario_yaml")
    except ScenarioError as exc:
        raise DamagedRunFile(f"damaged run file: {exc}") from None


def _read_open(f: h5py.File, path: Path, signals: tuple[str, ...] | None) -> RunFile:
    scenario = _scenario_of(f, path)
    metrics = _metrics_of(f, path)
    names = [n for n in f if n not in ("time", "metrics") and isinstance(f[n], h5py.Dataset)]
    extras = {}
    if "allan" in f:
        extras["allan"] = {"rate_hz": float(f["allan"].attrs["rate_hz"])}
        for name in f["allan"]:
            extras["allan"][name] = {k: f["allan"][name][k][()] for k in f["allan"][name]}
    if signals is not None:
        missing = [s for s in signals if s not in f]
        if missing:
            raise ScenarioError(f"{path}: run file has no signal {missing[0]!r} (output.signals?)")
        names = list(signals)
    if "time" not in f:
        raise DamagedRunFile(f"{path}: damaged run file (no time dataset)")
    time = _read_dataset(f["time"], path)
    traces = {}
    for n in names:
        traces[n] = _read_dataset(f[n], path)
        if traces[n].shape[:1] != time.shape[:1]:
            raise DamagedRunFile(
                f"{path}: damaged run file (trace {n!r} holds {len(traces[n])} samples, time {len(time)})"
            )
    try:
        seed = int(f.attrs["seed"])
    except (TypeError, ValueError):
        raise DamagedRunFile(f"{path}: damaged run file (seed is not an integer)") from None
    status = f.attrs["status"]
    return RunFile(
        path, scenario, str(status), seed, metrics, time, traces, {k: f.attrs[k] for k in f.attrs}, extras
    )
