"""Scenario validation: every bad input is exit code 2, one line, naming the field or file."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import PAPER
from typer.testing import CliRunner

from gyrocli.cli.main import app
from gyrocli.scenario import ScenarioError, load_scenario, split_override

BAD = sorted((Path(__file__).parent / "data" / "bad").glob("*.yaml"))
# What each bad file's message must name.
EXPECT = {
    "malformed_yaml": "malformed YAML",
    "unknown_key": "plant.mass",
    "wrong_type": "plant.m",
    "mass_zero": "plant.m",
    "negative_damping": "plant.dxx",
    "negative_noise": "noise.sigma",
    "stiffness_not_pd": "plant.kxy",
    "sample_rate_too_low": "simulation.sample_rate",
    "cutoff_at_nyquist": "angle.cutoff_hz",
    "window_outside_run": "metrics.angle_window",
    "python_tag": "malformed YAML",
    "not_a_mapping": "mapping",
    "missing_table_file": "rate.file",
    "unknown_rate_kind": "rate",
    "unknown_observer": "observer.kind",
    "unknown_initial_error_key": "observer.initial_error",
    "park_without_fit": "controller.park",
    "carousel_fade_too_long": "fade_s",
    "carousel_after_park": "controller.carousel.until_s",
    "park_into_window": "controller.park",
    "carousel_sampled": "controller.carousel",
    "carousel_nan": "controller.carousel.rate_dps",
    "duplicate_key": "duplicate key 'm'",
    "empty": "empty scenario",
    "alias_bomb": "expands to more than",
    "deep_nesting": "nesting deeper than",
    "binary": "binary",
    "not_utf8": "not valid UTF-8",
    "drift_overflow": "plant.drift.0.rate_per_s",
    "seed_too_large": "seed",
    "ekf_infinite": "observer.ekf.q_omega_dot",
    "too_few_samples": "simulation.duration",
    "cutoff_too_low_for_lag": "angle.cutoff_hz",
    "windows_past_short_run": "metrics.angle_window [0.5,1] -> [0.05,0.1]",
    "sample_rate_absurd": "simulation.sample_rate: 1e+15 Hz",
}


def test_every_bad_file_has_an_expectation():
    assert {p.stem for p in BAD} == set(EXPECT)


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_scenario_exit_2_one_line(path, tmp_path):
    out = tmp_path / "out.h5"
    result = CliRunner().invoke(app, ["run", str(path), "-o", str(out)])
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert EXPECT[path.stem] in lines[0]
    assert "Traceback" not in result.output
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_python_tag_never_runs(tmp_path):
    with pytest.raises(ScenarioError):
        load_scenario(Path(__file__).parent / "data" / "bad" / "python_tag.yaml")


def test_missing_file_and_unwritable_output(tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["run", str(tmp_path / "nope.yaml")])
    assert r.exit_code == 2 and "nope.yaml" in r.stderr
    r = runner.invoke(app, ["run", str(PAPER), "-o", str(tmp_path / "missing" / "x.h5")])
    assert r.exit_code == 2 and "cannot write" in r.stderr
    assert not (tmp_path / "missing").exists()


def test_set_values_are_yaml():
    assert split_override("observer.initial_error={m: 0.2, kxx: -0.2}") == (
        "observer.initial_error",
        {"m": 0.2, "kxx": -0.2},
    )
    assert split_override("angle.order=4") == ("angle.order", 4)
    with pytest.raises(ScenarioError):
        split_override("no_equals_sign")


def test_required_dotted_keys_exist():
    keys = {
        "seed": 7,
        "simulation.duration": 0.2,
        "simulation.sample_rate": 100e3,
        "noise.sigma": 1e-5,
        "plant.m": 2e-7,
        "plant.kxx": 60.0,
        "plant.kyy": 90.0,
        "plant.kxy": 10.0,
        "plant.dxx": 3e-6,
        "plant.dyy": 4e-6,
        "plant.dxy": 1e-7,
        "controller.w0_hz": 3100.0,
        "angle.order": 4,
        "angle.cutoff_hz": 150.0,
        "observer.kind": "lyapunov",
        "observer.initial_error": 0.1,
        "metrics.angle_window": [0.1, 0.2],
        "metrics.param_window": [0.1, 0.2],
    }
    sc, _ = load_scenario(PAPER, keys)
    assert sc.seed == 7 and sc.plant.m == 2e-7 and sc.angle.order == 4
    sc, _ = load_scenario(PAPER, {"observer.initial_error": {"m": 0.2, "kxx": -0.2}})
    assert sc.observer.initial_error == {"m": 0.2, "kxx": -0.2}


def test_set_with_a_bad_value_names_the_key(tmp_path):
    r = CliRunner().invoke(app, ["run", str(PAPER), "--set", "plant.m=-1", "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2 and "plant.m" in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_validate_prints_the_resolved_scenario():
    import yaml

    r = CliRunner().invoke(app, ["validate", str(PAPER), "--set", "seed=5"])
    assert r.exit_code == 0
    resolved = yaml.safe_load(r.stdout)
    assert resolved["seed"] == 5
    assert resolved["plant"]["kxx"] == 63.96
    assert resolved["observer"]["l31"] > 0  # defaults are filled in


def test_rate_table_relative_to_scenario(tmp_path):
    (tmp_path / "rate.csv").write_text("time_s,rate_dps\n0,0\n0.5,100\n1,100\n")
    scenario = tmp_path / "s.yaml"
    scenario.write_text("rate:\n  kind: table\n  file: rate.csv\n")
    sc, _ = load_scenario(scenario)
    assert Path(sc.rate.file).is_absolute()
    import numpy as np

    from gyrocli.pipeline.signals import rate

    np.testing.assert_allclose(rate(sc, np.array([0.25, 0.75])), np.deg2rad([50.0, 100.0]))


def test_reference_doc_is_current():
    from gyrocli.scenario import reference_markdown

    doc = Path(__file__).resolve().parent.parent / "docs" / "reference.md"
    assert doc.read_text() == reference_markdown(), "run python scripts/gen_reference.py"


def test_malformed_rate_table_is_bad_input(tmp_path):
    (tmp_path / "rate.csv").write_text("time_s,rate_dps\n0,zero\n1,100\n")
    scenario = tmp_path / "s.yaml"
    scenario.write_text("rate:\n  kind: table\n  file: rate.csv\n")
    r = CliRunner().invoke(app, ["run", str(scenario), "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2 and "rate.file" in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize(
    "overrides",
    [
        {},
        {"name": 'é ✓ "quoted": colon # hash', "description": "long words " * 40 + "\nnew line\n\ttab"},
        {"description": "- a dash: [a, b] {c}", "name": "yes"},
        {"name": "null", "seed": 2**62},
    ],
)
def test_scenario_yaml_block_by_block_is_the_whole_mapping_dumped(overrides):
    import yaml

    from gyrocli.scenario import scenario_yaml

    checked = 0
    for config in sorted(PAPER.parent.glob("*.yaml")):
        try:
            sc = load_scenario(config, overrides)[0]
        except ScenarioError:
            continue  # a sweep or a test plan, not a scenario
        assert scenario_yaml(sc) == yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False)
        checked += 1
    assert checked >= 8  # every shipped scenario
