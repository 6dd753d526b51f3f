"""The trace writer: every ``output.decimate``-th sample of the run's signals, for the run file.

Kept: the kernel's trace columns (``chunk.columns``: ``layout.TRACE_COLUMNS`` for the paper's
kernel), the true rate, eq. 11's angle, the measured and true angles, the rate gyro's angle where
the kernel estimates the rate (all deg), and the true value of every parameter that changes
(``true_<name>``).
"""

from __future__ import annotations

import numpy as np

from .chunks import Chunk, Part, RunContext, RunEnd, decimated
from .consumers import AngleErrors


class TraceWriter:
    """Decimated traces of a run (``output.traces``, ``output.decimate``)."""

    def __init__(self, angle_errors: AngleErrors) -> None:
        self.angle_errors = angle_errors

    def start(self, context: RunContext) -> None:
        plant = context.scenario.plant
        self.every, self.dt = context.scenario.output.decimate, context.dt
        self.varying = sorted({ev.parameter for ev in plant.events} | {d.parameter for d in plant.drift})
        self.kept: dict[str, list[np.ndarray]] = {}

    def _keep(self, name: str, value: np.ndarray) -> None:
        self.kept.setdefault(name, []).append(np.array(value, copy=True))

    def add(self, chunk: Chunk) -> None:
        rows, r = decimated(chunk.k0, chunk.n, self.every), chunk.readout
        self.columns = chunk.columns
        self._keep("time", (chunk.k0 + np.arange(chunk.n)[rows]) * self.dt)
        self._keep("trace", chunk.trace[:, rows])
        self._keep("omega", chunk.omega_true[rows])
        self._keep("phi", np.degrees(r.phi[rows]))
        self._keep("measured", np.degrees(r.measured[rows]))
        self._keep("truth", np.degrees(chunk.truth[rows]))
        if r.rate_angle is not None:
            self._keep("rate_int", np.degrees(r.rate_angle[rows]))
        for k in self.varying:
            self._keep(f"true_{k}", np.full(len(range(*rows.indices(chunk.n))), chunk.true_parameters[k]))

    def finish(self, end: RunEnd) -> Part:
        tr = np.concatenate(self.kept.pop("trace"), axis=1)
        cat = {k: np.concatenate(v) for k, v in self.kept.items()}
        out = {"time": cat["time"]}
        for j, name in enumerate(self.columns):
            out[name] = tr[j]
        out["omega"] = cat["omega"]
        out["phi"] = cat["phi"]
        # The angle's offset (the initial inclination) is arbitrary: the stored measured angle
        # is shifted so that its mean error over the window is zero, as the metrics assume.
        # The shift is the unwrapped mean, half turns included, since the angle is unwrapped.
        out["angle_measured"] = cat["measured"] - self.angle_errors.unwrapped_mean_deg
        out["angle_true"] = cat["truth"]
        if "rate_int" in cat:
            out["angle_rate_integrated"] = cat["rate_int"]
        out.update({k: v for k, v in cat.items() if k.startswith("true_")})
        return Part(traces=out)
