"""A scenario of a direct-angle method turned into the inputs of ``_methods.simulate``.

The true plant and the integration settings are one record of the paper kernel's
``layout.PARAMS_DTYPE`` (the fields the two kernels share, filled as the paper's run fills them);
the controller's settings are one record of ``_methods.PARAMS_DTYPE`` (methods.h), filled by
name; what the method knows of the plant (stiffness and damping per unit mass) comes in as a
:class:`Knowledge`, from the start-up calibration or the true plant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..scenario import Scenario
from . import _methods
from . import layout as L
from .inputs import plant_fields
from .layout import new_params

NX = _methods.STATE_DTYPE.itemsize // 8
_STATE = {name: _methods.STATE_DTYPE.fields[name][1] // 8 for name in _methods.STATE_DTYPE.names}
S_PLANT = slice(_STATE["plant"], _STATE["plant"] + 4)
S_INT_E, S_INT_Q, S_K1, S_K2 = _STATE["int_e"], _STATE["int_q"], _STATE["k1"], _STATE["k2"]
TRACE_COLUMNS = _methods.TRACE_DTYPE.names
NT = len(TRACE_COLUMNS)
COLUMN = {name: j for j, name in enumerate(TRACE_COLUMNS)}  # trace row of each signal
PLANT_ROWS = slice(COLUMN["x"], COLUMN["vy"] + 1)  # x, y, vx, vy: the true proof mass
READING_ROWS = slice(COLUMN["zx_pos"], COLUMN["zy"] + 1)  # zx_pos, zy_pos, zx, zy: what is read
STATUS_OK, STATUS_NONFINITE, STATUS_RUNAWAY = L.STATUS_OK, L.STATUS_NONFINITE, L.STATUS_RUNAWAY
STATUS_LOST = _methods.CONSTANTS["METHOD_LOST"]  # the status methods.h adds to contract.h's
LOST_FRACTION = 1.0e-4  # E2 below 1e-4 of its set point (the amplitude 1 %): the orbit is lost


@dataclass(frozen=True)
class Knowledge:
    """What the controller holds of the plant, per unit mass: K/m (1/s^2) and D/m (1/s)."""

    stiffness: np.ndarray
    damping: np.ndarray

    @classmethod
    def of_plant(cls, plant: dict[str, float]) -> Knowledge:
        m = plant["m"]
        k = np.array([[plant["kxx"], plant["kxy"]], [plant["kxy"], plant["kyy"]]]) / m
        d = np.array([[plant["dxx"], plant["dxy"]], [plant["dxy"], plant["dyy"]]]) / m
        return cls(k, d)

    @property
    def carrier(self) -> float:
        """The trimmed resonator's frequency: the root of the mean stiffness (rad/s)."""
        return math.sqrt(0.5 * np.trace(self.stiffness))

    def deviator(self, matrix: np.ndarray) -> np.ndarray:
        """The anisotropic (trace-free) part of a 2 x 2 matrix."""
        return matrix - 0.5 * np.trace(matrix) * np.eye(2)


def plant_record(sc: Scenario, plant: dict[str, float]) -> np.ndarray:
    """The true ``plant`` (SI) and the integration settings, as the kernel reads them: the
    fields of the paper kernel's record (contract.h's Params) that the two kernels share."""
    p = new_params()
    plant_fields(p, sc, plant)
    return p


def method_params(sc: Scenario, known: Knowledge, loops_on: bool) -> np.ndarray:
    """The controller's settings record for what the method ``known``s of the plant."""
    p = np.zeros(1, dtype=_methods.PARAMS_DTYPE)
    rec = p[0]
    rec["loops_on"] = int(loops_on)
    rec["mass"] = sc.plant.m  # the methods assume the mass known
    rec["w"] = known.carrier
    rec["e0"] = sc.plant.orbit.semi_major**2
    rec["lost"] = LOST_FRACTION
    rec["wf"] = 2 * math.pi * sc.controller.direct_angle.loop_filter_hz
    if sc.controller.kind == "whole_angle":
        _whole_angle(rec, sc, known)
    else:
        _energy_mode_tuning(rec, sc, known)
    return p


def _set_matrix(rec, names: tuple[str, str, str], matrix: np.ndarray) -> None:
    rec[names[0]], rec[names[1]], rec[names[2]] = matrix[0, 0], matrix[0, 1], matrix[1, 1]


def _whole_angle(rec, sc: Scenario, known: Knowledge) -> None:
    wa = sc.controller.whole_angle
    rec["ke"], rec["kei"] = wa.amplitude_gain_per_s, wa.amplitude_integral_per_s2
    rec["kq"], rec["kqi"] = wa.quadrature_gain_per_s, wa.quadrature_integral_per_s2
    if wa.stiffness_trim != "none":
        _set_matrix(rec, ("t11", "t12", "t22"), known.deviator(known.stiffness))
    if wa.damping_compensation != "none":
        _set_matrix(rec, ("f11", "f12", "f22"), known.deviator(known.damping))


def _energy_mode_tuning(rec, sc: Scenario, known: Knowledge) -> None:
    emt = sc.controller.energy_mode_tuning
    d = known.damping if emt.cross_damping else np.diag(np.diag(known.damping))
    rec["weighted"] = 1
    mean = 0.5 * np.trace(d)
    # W = D / d_bar; an undamped plant has nothing to weight by (W = I, the plain energy control).
    _set_matrix(rec, ("w11", "w12", "w22"), d / mean if mean > 0 else np.eye(2))
    rec["ke"] = emt.energy_gain_per_s
    rec["kq"], rec["kqi"] = emt.quadrature_gain_per_s, emt.quadrature_integral_per_s2
    rec["adapt_trim"] = 1
    rec["gamma"] = emt.adaptation_gain_per_s3


def initial_state(sc: Scenario) -> np.ndarray:
    """The plant's initial orbit (as the paper's kernel starts it); loops' integrators at 0."""
    o = sc.plant.orbit
    w = 2 * math.pi * sc.controller.w0_hz
    th = math.radians(o.inclination_deg)
    state = np.zeros(NX)
    state[0:2] = o.semi_major * math.cos(th), o.semi_major * math.sin(th)
    state[2:4] = -o.semi_minor * w * math.sin(th), o.semi_minor * w * math.cos(th)
    return state


def start_trim(state: np.ndarray, known: Knowledge) -> None:
    """Mode tuning starts from the known stiffness deviator: k1 = (kxx - kyy) / 2m, k2 = kxy / m."""
    dev = known.deviator(known.stiffness)
    state[S_K1], state[S_K2] = dev[0, 0], dev[0, 1]
