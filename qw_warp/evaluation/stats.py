"""Confidence intervals, relative levels and their printed form for the evaluation's statistics
(numpy only: the model cards and the report tables import them without Warp or JAX)."""

from __future__ import annotations

import math

import numpy as np

# Two-sided 95 % quantiles of Student's t distribution, t_{0.975, df}, for df = 1 .. 30.
_T975 = (
    12.706,
    4.303,
    3.182,
    2.776,
    2.571,
    2.447,
    2.365,
    2.306,
    2.262,
    2.228,
    2.201,
    2.179,
    2.160,
    2.145,
    2.131,
    2.120,
    2.110,
    2.101,
    2.093,
    2.086,
    2.080,
    2.074,
    2.069,
    2.064,
    2.060,
    2.056,
    2.052,
    2.048,
    2.045,
    2.042,
)


def t975(df: int) -> float:
    """``t_{0.975, df}``: the half-width of a 95 % interval in standard errors (1.96 beyond df = 30,
    where the t quantile is within 2 % of the normal one)."""
    if df < 1:
        return math.nan
    return _T975[df - 1] if df <= len(_T975) else 1.96


def mean_ci(values: np.ndarray) -> dict[str, float]:
    """Mean of independent samples (episodes, or training seeds) with the half-width of its 95 %
    confidence interval (Student's t), the sample standard deviation and n. NaN samples (an episode
    without such an event) are left out; fewer than two samples give a NaN half-width."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    n = int(values.size)
    if n == 0:
        return {"mean": math.nan, "ci95": math.nan, "std": math.nan, "n": 0}
    std = float(values.std(ddof=1)) if n > 1 else math.nan
    half = t975(n - 1) * std / math.sqrt(n) if n > 1 else math.nan
    return {"mean": float(values.mean()), "ci95": half, "std": std, "n": n}


def relative_level_db(
    energy: np.ndarray, reference: np.ndarray, resamples: int = 2000, seed: int = 0
) -> dict[str, float]:
    """``10 log10(mean(energy) / mean(reference))`` (dB) of two sets of per-episode acoustic-energy
    rates, with a 95 % interval from resampling the episodes of both sets (percentile bootstrap,
    seeded so that a report is reproducible). Negative means quieter than the reference."""
    energy = np.asarray(energy, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    energy, reference = energy[np.isfinite(energy)], reference[np.isfinite(reference)]
    if energy.size == 0 or reference.size == 0 or reference.mean() <= 0.0 or energy.mean() <= 0.0:
        return {"db": math.nan, "low": math.nan, "high": math.nan}
    rng = np.random.default_rng(seed)
    a = energy[rng.integers(0, energy.size, size=(resamples, energy.size))].mean(axis=1)
    b = reference[rng.integers(0, reference.size, size=(resamples, reference.size))].mean(axis=1)
    with np.errstate(divide="ignore"):
        boot = 10.0 * np.log10(a / b)
    low, high = np.percentile(boot[np.isfinite(boot)], [2.5, 97.5])
    return {
        "db": float(10.0 * math.log10(energy.mean() / reference.mean())),
        "low": float(low),
        "high": float(high),
    }


def fmt(x: float | None, digits: int = 3) -> str:
    """``x`` with ``digits`` decimals, ``-`` for a missing or NaN value."""
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def fmt_ci(stats: dict[str, float], digits: int = 3, scale: float = 1.0) -> str:
    """``mean +- half-width`` of a ``mean_ci`` dict (the half-width omitted when undefined)."""
    mean, half = scale * stats["mean"], scale * stats["ci95"]
    return fmt(mean, digits) if math.isnan(half) else f"{fmt(mean, digits)} +- {fmt(half, digits)}"
