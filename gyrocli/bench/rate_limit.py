"""The input-rate limit: the largest constant rate the loop holds, by bisection on the rate.

A rate is held when the run ends ok and its ``angle_error_max_deg`` is within the plan's
bound. The first round scans the plan's range (``scan_points`` rates per sign, log-spaced,
both ends included), so a limit outside the range is reported as such, never guessed, and a
loop that loses a band of rates and holds again above it is caught: the limit is the lowest
rate lost. Each later round tries ``probes`` rates per sign at once, log-spaced inside the
bracket between the highest rate held below that loss and the loss itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .plan import RateLimitTest


@dataclass
class Bracket:
    """What is known of one sign's limit, from every rate tried (deg/s -> held)."""

    results: dict[float, bool]

    @property
    def lost(self) -> float | None:
        """The lowest rate lost."""
        return min((r for r, ok in self.results.items() if not ok), default=None)

    @property
    def held(self) -> float | None:
        """The highest rate held below the lowest lost (a loop that holds a rate above one it
        lost is not trusted above the loss)."""
        lost = self.lost
        return max((r for r, ok in self.results.items() if ok and (lost is None or r < lost)), default=None)

    def candidates(self, test: RateLimitTest, first: bool) -> list[float]:
        """The rates to try in the next round."""
        if first:
            return [
                test.low_dps,
                *_log_spaced(test.low_dps, test.high_dps, test.scan_points - 2),
                test.high_dps,
            ]
        if self.held is None or self.lost is None:
            return []  # the limit is outside the range: nothing left to narrow
        return _log_spaced(self.held, self.lost, test.probes)


def _log_spaced(lo: float, hi: float, n: int) -> list[float]:
    """``n`` rates strictly inside (lo, hi), equally spaced in log, rounded to 4 digits."""
    ratio = math.log(hi / lo)
    return [float(f"{lo * math.exp(ratio * k / (n + 1)):.4g}") for k in range(1, n + 1)]


def held(status: str, metrics: dict | None, bound_deg: float) -> bool:
    """Whether a probe held its rate: ok, and its angle error within the bound."""
    err = (metrics or {}).get("angle_error_max_deg")
    return status == "ok" and err is not None and math.isfinite(err) and err <= bound_deg


def summary(brackets: dict[str, Bracket], tried: list[dict], test: RateLimitTest) -> dict:
    """The limit per sign and overall (the smaller of the two), with how it was bracketed."""
    per_sign = {}
    for sign, b in brackets.items():
        per_sign[sign] = {
            "held_dps": b.held,
            "lost_dps": b.lost,
            "below_range": b.held is None,
            "above_range": b.lost is None,
        }
    for sign, b in brackets.items():
        lost = b.lost
        above = sorted(r for r, ok in b.results.items() if ok and lost is not None and r > lost)
        per_sign[sign]["held_above_loss_dps"] = above  # a band lost, then held again
    helds = [b.held for b in brackets.values()]
    return {
        "limit_dps": min(helds) if all(h is not None for h in helds) else None,
        "per_sign": per_sign,
        "error_bound_deg": test.error_bound_deg,
        "tried": tried,
    }
