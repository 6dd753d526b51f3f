"""The test plan: which test series run, at which rates, frequencies and lengths.

A plan file holds one block per series (scale_factor, drift, rate_limit, transfer, noise,
turn_on); a block left out keeps its defaults, ``enabled: false`` skips the series. The
defaults are the full plan (``configs/plan_ieee1431.yaml`` spells them out);
``configs/plan_quick.yaml`` is a plan that runs in about a minute on two cores.

Every run of a plan is the scenario's own gyroscope (plant, noise, observer, controller,
angle flow, start-up fit, calibration); the plan replaces only the rate after the start-up
period (``startup_s``, default the scenario's ``rate.start_s``), the duration and the windows.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import Field, ValidationError, model_validator

from ..scenario import ScenarioError, format_validation_error, read_yaml
from ..scenario.block import Block

Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]
Rates = Annotated[list[Positive], Field(min_length=1, max_length=32)]


class _Series(Block):
    enabled: bool = Field(True, description="run this test series")


class ScaleFactorTest(_Series):
    rates_dps: Rates = Field(
        [10.0, 30.0, 100.0, 300.0, 1000.0], description="constant input rates, each run at + and - (deg/s)"
    )
    turns: Positive = Field(1.0, description="each run turns the table at least this many full turns")
    min_window_s: Positive = Field(0.2, description="shortest scored window of a run (s)")
    decimate: Annotated[int, Field(ge=1)] = Field(100, description="store every n-th sample for the fit")


class DriftTest(_Series):
    rates_dps: Rates = Field(
        [100.0],
        description="slow constant rates, each run at + and -, so the pattern visits every angle (deg/s)",
    )
    turns: Positive = Field(2.0, description="full turns of the table in each run")
    decimate: Annotated[int, Field(ge=1)] = Field(100, description="store every n-th sample for the fit")


class RateLimitTest(_Series):
    low_dps: Positive = Field(
        100.0, description="bisection's lower end: a rate the loop is expected to hold (deg/s)"
    )
    high_dps: Positive = Field(1.0e6, description="its upper end: a rate it is expected to lose (deg/s)")
    scan_points: Annotated[int, Field(ge=2, le=64)] = Field(
        9, description="first round: rates per sign, log-spaced over low_dps-high_dps, ends included"
    )
    rounds: Annotated[int, Field(ge=1, le=20)] = Field(5, description="rounds, the scan included")
    probes: Annotated[int, Field(ge=1, le=16)] = Field(
        2, description="rates tried at once in each later round, per sign (log-spaced inside the bracket)"
    )
    window_s: Positive = Field(0.2, description="scored window of each probe, after the settling time (s)")
    error_bound_deg: Positive = Field(
        10.0,
        description="the loop holds a rate if the run is ok and its angle_error_max_deg is within this (deg)",
    )

    @model_validator(mode="after")
    def _bracket(self) -> RateLimitTest:
        if self.high_dps <= self.low_dps:
            raise ValueError("high_dps must be above low_dps")
        return self


class TransferTest(_Series):
    frequencies_hz: Annotated[list[Positive], Field(min_length=2, max_length=64)] = Field(
        [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 180.0, 200.0, 220.0, 250.0, 300.0, 400.0, 500.0],
        description="frequencies of the sinusoidal input rate (Hz)",
    )
    angle_amplitude_deg: Positive = Field(
        30.0, description="amplitude of the table angle (deg), large for a clear phase at low frequency"
    )
    max_rate_dps: Positive = Field(
        2000.0, description="the rate amplitude is capped here (the angle amplitude falls above it) (deg/s)"
    )
    cycles: Positive = Field(20.0, description="periods of the input in the scored window (at least)")
    min_window_s: Positive = Field(0.2, description="shortest scored window (s)")
    samples_per_period: Annotated[int, Field(ge=8)] = Field(
        40, description="stored samples per period of the input at least (sets the decimation)"
    )


class NoiseTest(_Series):
    duration_s: Positive = Field(120.0, description="length of the zero-rate record after the start-up (s)")
    allan_rate_hz: Positive = Field(1000.0, description="block rate of the Allan series (Hz)")


class TurnOnTest(_Series):
    angle_accuracy_deg: Positive = Field(
        0.5, description="turn-on time: until the angle error stays within this (deg)"
    )
    average_s: Positive = Field(
        0.05, description="the angle error is averaged over this window before it is held to the accuracy (s)"
    )
    parameter_tolerance: Positive = Field(
        0.01, description="turn-on time: until every estimated parameter stays within this relative error"
    )
    decimate: Annotated[int, Field(ge=1)] = Field(100, description="store every n-th sample of the record")


class Plan(Block):
    name: str = Field("ieee1431", description="a short name of the plan")
    startup_s: NonNegative | None = Field(
        None,
        description="start-up period before the plan's rate begins (s); default: the scenario's rate.start_s",
    )
    settle_s: NonNegative = Field(
        1.0, description="after the rate begins, before a window opens: the observer's transient (s)"
    )
    scale_factor: ScaleFactorTest = Field(
        default_factory=ScaleFactorTest, description="scale-factor test series"
    )
    drift: DriftTest = Field(
        default_factory=DriftTest, description="drift-rate test series (pattern-angle dependence)"
    )
    rate_limit: RateLimitTest = Field(
        default_factory=RateLimitTest, description="input-rate limit by bisection"
    )
    transfer: TransferTest = Field(
        default_factory=TransferTest, description="frequency response to a sinusoidal rate"
    )
    noise: NoiseTest = Field(default_factory=NoiseTest, description="zero-rate record: Allan deviation, bias")
    turn_on: TurnOnTest = Field(
        default_factory=TurnOnTest, description="turn-on time, from the zero-rate record"
    )


def load_plan(path: str | Path | None) -> Plan:
    """The plan in ``path`` (None: the full plan's defaults), validated.

    Raises
    ------
    ScenarioError
        One line naming the file and the key.
    """
    if path is None:
        return Plan()
    raw = read_yaml(Path(path), "plan")
    if not isinstance(raw, dict):
        raise ScenarioError(f"{path}: a plan is a mapping of test series")
    try:
        return Plan.model_validate(raw)
    except ValidationError as exc:
        raise ScenarioError(format_validation_error(exc, str(path), raw, Plan)) from None
