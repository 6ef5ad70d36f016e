"""Statistics of a sweep: binomial confidence intervals of a yield, rank correlations.

Examples
--------
>>> ci = binomial_interval(0, 100, method="clopper-pearson")
>>> round(ci.high, 4)  # 1 - 0.025 ** (1 / 100)
0.0362
>>> wilson = binomial_interval(50, 100, method="wilson")
>>> round(wilson.low, 4), round(wilson.high, 4)
(0.4038, 0.5962)
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..errors import ParameterError

__all__ = ["INTERVAL_METHODS", "Driver", "YieldEstimate", "binomial_interval", "rank_drivers"]

#: Confidence-interval methods of :func:`binomial_interval`.
INTERVAL_METHODS = ("clopper-pearson", "wilson")


@dataclass(frozen=True)
class YieldEstimate:
    """``passed`` of ``runs`` met every spec; ``estimate = passed / runs`` with the two-sided
    ``confidence`` interval ``[low, high]`` of ``method``."""

    passed: int
    runs: int
    estimate: float
    low: float
    high: float
    confidence: float
    method: str

    def to_dict(self) -> dict:
        """Plain ``{field: value}``."""
        return asdict(self)

    def __str__(self) -> str:
        return (f"{100 * self.estimate:.1f} % ({self.passed}/{self.runs}), "
                f"{100 * self.confidence:g} % CI [{100 * self.low:.1f}, {100 * self.high:.1f}] %"
                f" ({self.method})")


def binomial_interval(passed: int, runs: int, *, confidence: float = 0.95,
                      method: str = "clopper-pearson") -> YieldEstimate:
    """Two-sided confidence interval of a proportion from ``passed`` successes in ``runs``.

    Parameters
    ----------
    passed, runs : int
        Successes and trials (``0 <= passed <= runs``, ``runs >= 1``).
    confidence : float
        In (0, 1); 0.95 by default.
    method : {"clopper-pearson", "wilson"}
        Clopper-Pearson: the exact interval from the beta quantiles (coverage at least the
        nominal level for every true proportion; conservative). Wilson: the score interval
        ``(p + z²/2n ± z sqrt(p(1-p)/n + z²/4n²)) / (1 + z²/n)`` (coverage close to nominal
        on average, narrower).

    Raises
    ------
    ParameterError
        On counts or a confidence out of range, or an unknown method.
    """
    if method not in INTERVAL_METHODS:
        raise ParameterError(f"method must be one of {INTERVAL_METHODS}; received {method!r}")
    if not (isinstance(runs, int | np.integer) and runs >= 1):
        raise ParameterError(f"runs must be an integer >= 1; received {runs!r}")
    if not (isinstance(passed, int | np.integer) and 0 <= passed <= runs):
        raise ParameterError(f"passed must be an integer in [0, runs = {runs}]; received "
                             f"{passed!r}")
    if not 0.0 < confidence < 1.0:
        raise ParameterError(f"confidence must be in (0, 1); received {confidence!r}")
    from scipy import stats

    k, n, alpha = int(passed), int(runs), 1.0 - confidence
    p = k / n
    if method == "clopper-pearson":
        low = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2, k, n - k + 1))
        high = 1.0 if k == n else float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k))
    else:
        z = float(stats.norm.ppf(1 - alpha / 2))
        centre = (p + z * z / (2 * n)) / (1 + z * z / n)
        half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
        low, high = max(0.0, centre - half), min(1.0, centre + half)
    return YieldEstimate(k, n, p, low, high, confidence, method)


@dataclass(frozen=True)
class Driver:
    """Spearman rank correlation ``rho`` of one sampled parameter with a response, and its
    two-sided p-value (``nan`` when the parameter or the response is constant)."""

    parameter: str
    rho: float
    p_value: float

    def to_dict(self) -> dict:
        """Plain ``{field: value}``."""
        return asdict(self)


def rank_drivers(samples: dict[str, np.ndarray], response: np.ndarray) -> list[Driver]:
    """Which sampled parameters drive ``response`` (e.g. 1 for a failed run, 0 for a pass, or
    a metric), by Spearman rank correlation, sorted by ``|rho|`` (largest first).

    Rows where ``response`` is not finite are left out. Spearman's rho is Pearson's correlation
    of the ranks (ties get their mean rank), so it measures any monotone dependence and does
    not care about the parameter's units or distribution.
    """
    from scipy import stats

    r = np.asarray(response, dtype=float)
    keep = np.isfinite(r)
    out = []
    for name, values in samples.items():
        v = np.asarray(values, dtype=float)[keep]
        rr = r[keep]
        if v.size < 3 or np.ptp(v) == 0 or np.ptp(rr) == 0:
            out.append(Driver(name, math.nan, math.nan))
            continue
        res = stats.spearmanr(v, rr)
        out.append(Driver(name, float(res.statistic), float(res.pvalue)))
    return sorted(out, key=lambda d: -abs(d.rho) if math.isfinite(d.rho) else 0.0)
