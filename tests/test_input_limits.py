"""Input that could exhaust memory or time, or be silently misread, is refused before any work.

One test per class: YAML alias bombs, nesting depth, duplicate keys, binary and non-UTF-8
files, empty files, mapping overrides, unknown keys, the cost budget, and the numeric edge
cases (overflowing drifts, seeds, runs too short for their filters, windows past the end, a
filter delay longer than the angle window, non-finite numbers anywhere). Each refusal is
exit 2 with one line on stderr naming the key or the file, and nothing written.
"""

from __future__ import annotations

import re
import shlex
import tracemalloc
from pathlib import Path

import pytest
import yaml
from conftest import PAPER, SHORT
from typer.testing import CliRunner

from gyrocli.cli.main import app
from gyrocli.scenario import ScenarioError, apply_overrides, build_scenario, load_scenario, read_yaml
from gyrocli.scenario import budget as budget_module
from gyrocli.scenario.yaml_io import MAX_BYTES, load_text

SHORT_SET = [arg for key, value in SHORT.items() for arg in ("--set", f"{key}={value}")]

BILLION_LAUGHS = "\n".join(
    ['lol0: &lol0 "lollollollollollollollollollollollollollollollollollollollollollollol"']
    + [f"lol{i}: &lol{i} [" + ", ".join([f"*lol{i - 1}"] * 10) + "]" for i in range(1, 10)]
    + ["name: *lol9"]
)


def refused(args: list[str], *expect: str, tmp_path: Path | None = None) -> str:
    """Run the CLI; assert exit 2 with one line naming each of ``expect``; return the line."""
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 2, (r.exit_code, r.output)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.output
    for text in expect:
        assert text in lines[0], lines[0]
    if tmp_path is not None:
        assert not any(p.suffix == ".h5" for p in tmp_path.rglob("*")), list(tmp_path.rglob("*"))
    return lines[0]


def write(tmp_path: Path, text: str | bytes, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


# ---------------------------------------------------------------------------- the reader


def test_billion_laughs_is_refused_without_expanding(tmp_path):
    assert len(BILLION_LAUGHS) < 2000  # under 2 KB of text, 10^9 strings once expanded
    path = write(tmp_path, BILLION_LAUGHS)
    refused(["validate", str(path)], "s.yaml", "expands to more than")
    tracemalloc.start()
    with pytest.raises(ScenarioError, match="expands to more than"):
        read_yaml(path)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 5_000_000, peak  # bounded: the document is measured, never expanded


def test_alias_bomb_in_a_set_value_and_a_sweep_file(tmp_path):
    bomb = "{" + BILLION_LAUGHS.replace("\n", ", ") + "}"
    refused(["validate", str(PAPER), "--set", f"reference.metrics={bomb}"], "--set", "expands to more than")
    sweep = write(tmp_path, BILLION_LAUGHS.replace("name:", "description:") + f"\nbase: {PAPER}\n", "sw.yaml")
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "sw.yaml", "expands to more than")
    assert not (tmp_path / "o").exists()


def test_recursive_alias_is_refused(tmp_path):
    refused(["validate", str(write(tmp_path, "name: x\nreference: {metrics: &m {a: *m}}\n"))], "own anchor")


def test_a_few_aliases_still_work(tmp_path):
    text = "name: x\nexcitation:\n  x: &tone {amplitude_n: 1.0e-6, frequency_hz: 400.0}\n  y: *tone\n"
    sc, _ = load_scenario(write(tmp_path, text))
    assert sc.excitation.y.frequency_hz == 400.0


@pytest.mark.parametrize(
    "text",
    ["name: x\nreference: {metrics: " + "[" * 5000 + "]" * 5000 + "}\n"]
    + ["".join("  " * i + f"k{i}:\n" for i in range(40)) + "  " * 40 + "x: 1\n"],
    ids=["flow", "block"],
)
def test_deep_nesting_is_refused_in_one_line(tmp_path, text):
    refused(["validate", str(write(tmp_path, text))], "nesting deeper than 32 levels")


@pytest.mark.parametrize(
    ("text", "line"),
    [
        ("name: a\nplant:\n  m: 1.8e-7\n  kxx: 60\n  m: 2.0e-7\n", "line 5"),
        ("name: a\nplant: {m: 1.8e-7, m: 2.0e-7}\n", "line 2"),
        ("name: a\nseed: 1\nname: b\n", "line 3"),
    ],
    ids=["block", "flow", "top"],
)
def test_duplicate_keys_are_errors_naming_key_and_line(tmp_path, text, line):
    key = "'name'" if "name: b" in text else "'m'"
    refused(["validate", str(write(tmp_path, text))], f"duplicate key {key}", line)


def test_duplicate_keys_in_set_values_and_sweep_files(tmp_path):
    refused(
        ["validate", str(PAPER), "--set", "plant.orbit={semi_major: 1e-6, semi_major: 2e-6}"], "duplicate"
    )
    sweep = write(tmp_path, f"base: {PAPER}\nseeds: 2\nseeds: 3\n", "sw.yaml")
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "sw.yaml", "duplicate key 'seeds'", "line 3")


@pytest.mark.parametrize(
    ("data", "expect"),
    [
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR", "binary"),
        (b"name: caf\xe9\n", "not valid UTF-8"),
        (b"\xff\xfename: x\n", "not valid UTF-8"),
    ],
    ids=["png", "latin1", "utf16-bom"],
)
def test_binary_and_non_utf8_files(tmp_path, data, expect):
    path = write(tmp_path, data)
    refused(["validate", str(path)], "s.yaml", expect)
    refused(["run", str(path), "-o", str(tmp_path / "x.h5")], expect, tmp_path=tmp_path)
    refused(["sweep", str(path), "-o", str(tmp_path / "o")], expect)


def test_oversized_file_is_refused_before_it_is_read(tmp_path):
    path = write(tmp_path, "name: x\ndescription: '" + "a" * (MAX_BYTES + 10) + "'\n")
    refused(["validate", str(path)], "larger than")


@pytest.mark.parametrize(
    "text", ["", "# only a comment\n", "---\n", "{}\n"], ids=["blank", "comment", "doc", "braces"]
)
def test_empty_scenario_is_refused(tmp_path, text):
    path = write(tmp_path, text)
    refused(["run", str(path), "-o", str(tmp_path / "x.h5")], "empty scenario", tmp_path=tmp_path)
    refused(["sweep", str(write(tmp_path, text, "sw.yaml")), "-o", str(tmp_path / "o")], "empty sweep")


def test_constructor_failures_are_one_line():
    with pytest.raises(ScenarioError, match="malformed YAML value"):
        load_text("seed: " + "9" * 5000, "f")
    with pytest.raises(ScenarioError, match="month must be"):
        load_text("name: 2001-13-45", "f")


# ---------------------------------------------------------------------------- --set


def test_a_mapping_override_merges_into_the_block(tmp_path):
    r = CliRunner().invoke(app, ["validate", str(PAPER), "--set", "plant.orbit={semi_major: 2e-6}"])
    assert r.exit_code == 0, r.output
    orbit = yaml.safe_load(r.stdout)["plant"]["orbit"]
    assert orbit == {"semi_major": 2e-6, "semi_minor": 0.3e-6, "inclination_deg": 0.0}
    # Nested: a mapping two levels deep merges at every level.
    sc, _ = load_scenario(PAPER, {"controller": {"carousel": {"rate_dps": 100.0, "until_s": 0.2}}})
    assert sc.controller.w0_hz == 3200.0 and sc.controller.carousel.fade_s == 0.01


def test_a_mapping_that_changes_the_kind_replaces_the_block():
    sc, _ = load_scenario(PAPER, {"rate": {"kind": "step", "value_dps": 50.0}})
    assert sc.rate.kind == "step" and sc.rate.start_s == 0.0  # not the paper rate's 0.5 s
    sc, _ = load_scenario(PAPER, {"rate": {"frequency_hz": 20.0}})  # same kind: merged
    assert sc.rate.kind == "paper" and sc.rate.amplitude_dps == 200.0 and sc.rate.frequency_hz == 20.0


def test_a_number_walks_into_a_list():
    raw = {"plant": {"events": [{"time_s": 0.5, "parameter": "dxx", "scale": 2.0}]}}
    out = apply_overrides(raw, {"plant.events.0.time_s": 0.6})
    assert out["plant"]["events"][0] == {"time_s": 0.6, "parameter": "dxx", "scale": 2.0}
    assert raw["plant"]["events"][0]["time_s"] == 0.5  # the input is not changed
    with pytest.raises(ScenarioError, match="plant.events.3"):
        apply_overrides(raw, {"plant.events.3.time_s": 0.6})


@pytest.mark.parametrize("item", ["plant..m=1", ".m=1", "plant.m.=1", "pl ant.m=1", "=1"])
def test_malformed_dotted_keys(item):
    refused(["validate", str(PAPER), "--set", item], "--set")


# ---------------------------------------------------------------------------- messages


@pytest.mark.parametrize(
    ("override", "expect"),
    [
        ("observer.l3=1", "unknown key 'observer.l3' (did you mean 'observer.l31'?)"),
        ("plnt.m=1", "unknown key 'plnt' (did you mean 'plant'?)"),
        (
            "observer.gamma0={omegaa: 1}",
            "unknown key 'observer.gamma0.omegaa' (did you mean 'observer.gamma0.omega'?)",
        ),
        ("observer.ekf.q_omga=1", "unknown key 'observer.ekf.q_omga' (did you mean 'observer.ekf.q_omega'?)"),
        ("rate.frequncy_hz=1", "unknown key 'rate.frequncy_hz' (did you mean 'rate.frequency_hz'?)"),
        ("observer.gamma0=-1", "observer.gamma0: Input should be greater than 0 (got -1)"),
        ("observer.initial_error={kxx: .inf}", "observer.initial_error.kxx: Input should be a finite number"),
    ],
)
def test_errors_name_the_key_as_written(override, expect):
    line = refused(["validate", str(PAPER), "--set", override], expect)
    for internal in ("constrained-float", "dict[", "function-", "Extra inputs", "[key]", ".paper."):
        assert internal not in line, line


def test_unknown_key_in_a_list_item_and_in_a_sweep(tmp_path):
    events = "plant.events=[{time_s: 0.5, parameter: dxx, scael: 2}]"
    refused(
        ["validate", str(PAPER), "--set", events],
        "unknown key 'plant.events.0.scael' (did you mean 'plant.events.0.scale'?)",
    )
    sweep = write(tmp_path, f"base: {PAPER}\nseds: 3\n", "sw.yaml")
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "unknown key 'seds' (did you mean 'seeds'?)")


# ---------------------------------------------------------------------------- the budget


def test_a_long_run_is_refused_with_its_estimate(tmp_path):
    line = refused(
        ["run", str(PAPER), "--set", "simulation.duration=1e6", "-o", str(tmp_path / "x.h5")], "--allow-large"
    )
    assert re.search(r"2e\+11 samples, ~[\d.]+ TB of memory, ~[\d.]+ days", line), line
    assert list(tmp_path.iterdir()) == []
    # Metrics only, decimated: still beyond the time limit.
    refused(
        ["validate", str(PAPER), "--set", "simulation.duration=1e5", "--set", "output.traces=false"],
        "h (limits",
    )
    r = CliRunner().invoke(app, ["validate", str(PAPER), "--set", "simulation.duration=1e5", "--allow-large"])
    assert r.exit_code == 0, r.output


def test_allow_large_runs_what_the_budget_refuses(tmp_path, monkeypatch):
    monkeypatch.setattr(budget_module, "TIME_LIMIT_S", 1e-3)
    out = tmp_path / "x.h5"
    refused(["run", str(PAPER), *SHORT_SET, "-o", str(out)], "too large", "--allow-large", tmp_path=tmp_path)
    r = CliRunner().invoke(app, ["run", str(PAPER), *SHORT_SET, "-o", str(out), "--allow-large", "--json"])
    assert r.exit_code == 0, r.output
    assert out.is_file()


def test_a_billion_seeds_are_refused_before_anything_is_allocated(tmp_path):
    sweep = write(tmp_path, f"base: {PAPER}\nseeds: 1000000000\n", "sw.yaml")
    tracemalloc.start()
    line = refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "sw.yaml", "--allow-large")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert "2e+14 samples" in line and peak < 50_000_000, (line, peak)
    assert not (tmp_path / "o").exists()


def test_a_grid_that_lengthens_runs_counts_each_point(tmp_path):
    sweep = write(
        tmp_path, f"base: {PAPER}\nseeds: 2\ngrid:\n  simulation.duration: [1.0, 1.0e5]\n", "sw.yaml"
    )
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "--allow-large")


def test_budget_counts_match_the_simulator():
    from gyrocli.kernel.layout import NT
    from gyrocli.pipeline.consumers import ZERO_PHASE_MAX_SAMPLES

    assert budget_module.KERNEL_COLUMNS == NT
    assert budget_module.ZERO_PHASE_MAX_SAMPLES == ZERO_PHASE_MAX_SAMPLES


def test_every_shipped_scenario_is_within_the_budget():
    for path in sorted((PAPER.parent).glob("*.yaml")):
        if not path.name.startswith(("sweep", "plan")):  # sweep files and test plans are not scenarios
            sc, _ = load_scenario(path)
            budget_module.check_budget(budget_module.run_cost(sc), str(path))


# ---------------------------------------------------------------------------- numbers


@pytest.mark.parametrize(
    ("override", "expect"),
    [
        ("simulation.duration=1e300", "simulation.duration"),
        ("simulation.sample_rate=1e15", "simulation.sample_rate"),
        ("angle.cutoff_hz=1e-4", "angle.cutoff_hz"),
        ("plant.drift=[{parameter: kxx, kind: exponential, rate_per_s: 1000}]", "plant.drift.0.rate_per_s"),
        ("plant.drift=[{parameter: kxx, rate_per_s: 1e308}]", "plant.drift.0.rate_per_s"),
        ("seed=18446744073709551616", "seed"),
        ("seed=-1", "seed"),
        ("observer.ekf.q_omega=.inf", "observer.ekf.q_omega"),
        ("observer.ekf.r=.nan", "observer.ekf.r"),
    ],
)
def test_numeric_edge_cases_name_the_field(override, expect, tmp_path):
    refused(["run", str(PAPER), "--set", override, "-o", str(tmp_path / "x.h5")], expect, tmp_path=tmp_path)


def test_the_largest_seed_runs_and_is_stored(tmp_path):
    out = tmp_path / "x.h5"
    r = CliRunner().invoke(
        app, ["run", str(PAPER), *SHORT_SET, "--seed", str(2**64 - 1), "-o", str(out), "--json"]
    )
    assert r.exit_code == 0, r.output
    from gyrocli.storage.runfile import read_run

    assert read_run(out).scenario.seed == 2**64 - 1


@pytest.mark.parametrize("seeds", ["[1, 18446744073709551616]", "[-1, 2]"])
def test_sweep_seeds_out_of_range(tmp_path, seeds):
    sweep = write(tmp_path, f"base: {PAPER}\nseeds: {seeds}\n", "sw.yaml")
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "seeds")
    sweep = write(tmp_path, f"base: {PAPER}\nseeds: 3\nseed: 18446744073709551616\n", "sw.yaml")
    refused(["sweep", str(sweep), "-o", str(tmp_path / "o")], "seed")


def test_a_run_too_short_for_its_filters(tmp_path):
    # 0.15 ms: 30 samples, fewer than the zero-phase reference pads a 12th-order filter by (39).
    args = [
        "run",
        str(PAPER),
        "--set",
        "simulation.duration=1.5e-4",
        "--set",
        "metrics.angle_window=[0,1.5e-4]",
    ]
    args += ["--set", "metrics.param_window=[0,1.5e-4]", "--set", "metrics.state_window=[0,1e-4]"]
    line = refused([*args, "--set", "angle.order=12", "-o", str(tmp_path / "x.h5")], "simulation.duration")
    assert "30 samples" in line and "angle.order: 12 needs more than 39" in line
    refused(["validate", str(PAPER), "--set", "simulation.duration=1e-6"], "0 samples")  # no sample at all
    from scipy import signal

    from gyrocli.scenario.limits import zero_phase_padding

    for order in range(1, 13):  # the padding scipy's sosfiltfilt applies, from its own rule
        sos = signal.butter(order, 0.01, output="sos")
        expect = 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
        assert zero_phase_padding(order) == expect, order


def test_a_filter_delay_longer_than_the_angle_window(tmp_path):
    """A 10 Hz low-pass at 200 kHz: its delay (~50 ms, past a 20 ms run) cannot be measured
    where the lag compensation measures it, so the scenario is refused; without the lag
    compensation it runs."""
    out = tmp_path / "x.h5"
    args = ["run", str(PAPER), "--set", "simulation.duration=0.02", "--set", "metrics.angle_window=[0,0.02]"]
    args += [
        "--set",
        "metrics.param_window=[0,0.02]",
        "--set",
        "rate.start_s=0",
        "--set",
        "angle.cutoff_hz=10",
    ]
    refused([*args, "-o", str(out)], "angle.cutoff_hz: 10 Hz is too low", "at least 30 Hz", tmp_path=tmp_path)
    r = CliRunner().invoke(app, [*args, "--set", "angle.lag_compensation=false", "-o", str(out), "--json"])
    assert r.exit_code == 0 and "Traceback" not in r.output, r.output
    # Shorter than the delay at a corner it can measure: no lag-compensated sample, null metrics.
    short = [a.replace("0.02", "0.01").replace("cutoff_hz=10", "cutoff_hz=40") for a in args]  # lag 13 ms
    r = CliRunner().invoke(app, [*short, "-o", str(out), "--json"])
    assert r.exit_code == 0 and '"angle_error_std_deg": null' in r.stdout, r.output


def test_windows_past_a_shorter_run_say_what_to_move_and_the_advice_works(tmp_path):
    line = refused(
        ["validate", str(PAPER), "--set", "simulation.duration=0.1"],
        "metrics.angle_window [0.5,1] -> [0.05,0.1]",
    )
    assert "metrics.param_window [0.7,1] -> [0.07,0.1]" in line and "rate.start_s 0.5 -> 0.05" in line
    advice = shlex.split(line.split("e.g. ", 1)[1].split(";")[0])
    r = CliRunner().invoke(app, ["validate", str(PAPER), "--set", "simulation.duration=0.1", *advice])
    assert r.exit_code == 0, r.output
    resolved = yaml.safe_load(r.stdout)
    assert resolved["metrics"]["angle_window"] == [0.05, 0.1] and resolved["rate"]["start_s"] == 0.05
    # A rate that never starts is a zero-rate run, not an error.
    sc, _ = load_scenario(PAPER, {**SHORT, "rate.start_s": 5.0})
    assert sc.rate.start_s == 5.0


@pytest.mark.parametrize("bad", ["nan", "inf", "-inf"])
def test_non_finite_rate_table_rows(tmp_path, bad):
    (tmp_path / "rate.csv").write_text(f"time_s,rate_dps\n0,0\n0.5,{bad}\n1,100\n")
    scenario = write(tmp_path, "rate:\n  kind: table\n  file: rate.csv\n")
    refused(
        ["run", str(scenario), "-o", str(tmp_path / "x.h5")],
        "rate.file",
        "row 2",
        "not finite",
        tmp_path=tmp_path,
    )


def _float_keys(tree: dict, prefix: str = "") -> list[tuple[str, object]]:
    """Every number of a resolved scenario (and its optional numbers left at none)."""
    out = []
    for key, value in tree.items():
        if isinstance(value, dict) and value:
            out += _float_keys(value, f"{prefix}{key}.")
        elif isinstance(value, list) and len(value) == 2 and all(isinstance(v, float) for v in value):
            out.append((f"{prefix}{key}", [value[0], "X"]))  # a window
        elif isinstance(value, float) or value is None:
            out.append((f"{prefix}{key}", "X"))
    return out


@pytest.mark.parametrize("bad", [float("inf"), float("nan"), -float("inf")], ids=["inf", "nan", "-inf"])
def test_no_number_of_a_scenario_accepts_nan_or_infinity(bad):
    resolved = load_scenario(PAPER)[0].model_dump(mode="json")
    assert "q_omega" in resolved["observer"]["ekf"]  # validated whatever the observer
    keys = [(k, v) for k, v in _float_keys(resolved) if not k.startswith("reference.")]
    assert len(keys) > 80
    for key, template in keys:
        value = [template[0], bad] if isinstance(template, list) else bad
        with pytest.raises(ScenarioError) as err:
            build_scenario(apply_overrides(resolved, {key: value}), "s")
        assert key.rsplit(".", 1)[0] in str(err.value), (key, str(err.value))


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (["run", str(PAPER), "--seed", "abc"], "Invalid value for '--seed'"),
        (["run"], "Missing argument 'scenario'"),
        (["run", str(PAPER), "--bogus"], "No such option: --bogus"),
        (["init", "--from", "nope"], "'nope' is not one of 'paper', 'calibrated', 'minimal'"),
        (["frobnicate"], "No such command 'frobnicate'"),
    ],
)
def test_usage_errors_are_one_line_not_a_box(args, expect):
    line = refused(args, expect)
    assert "│" not in line and "╭" not in line
