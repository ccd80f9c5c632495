"""The 11 functionals against a straightforward per-window reference (numpy/scipy)."""

import numpy as np
import pytest
import scipy.stats

from dyad.features.functionals import causal_functionals
from dyad.features.names import FUNCTIONALS


def reference(rows: np.ndarray, n: int, length: int, min_valid: int, empty: float) -> np.ndarray:
    out = np.full((n, rows.shape[1], len(FUNCTIONALS)), empty)
    m = len(rows) - n
    for t in range(n):
        end = m + t + 1
        win = rows[max(0, end - length) : end]
        for d in range(rows.shape[1]):
            v = win[:, d][np.isfinite(win[:, d])]
            if len(v) < min_valid:
                continue
            std = v.std()
            flat = std <= 1e-9 * (1 + abs(v.mean()))
            q1, med, q3 = np.percentile(v, [25, 50, 75])
            out[t, d] = [
                v.mean(),
                std,
                0.0 if flat else scipy.stats.skew(v),
                0.0 if flat else scipy.stats.kurtosis(v),
                v.max() - v.min(),
                v.min(),
                v.max(),
                q1,
                q3,
                med,
                q3 - q1,
            ]
    return out.reshape(n, -1)


@pytest.mark.parametrize("history", [0, 5, 39])
def test_matches_reference_with_gaps(history):
    rng = np.random.default_rng(0)
    rows = rng.standard_normal((history + 60, 4)) * [1, 10, 0.1, 3] + [0, -50, 1, 20]
    rows[rng.random(rows.shape) < 0.3] = np.nan  # unvoiced frames
    rows[20:50, 3] = np.nan  # a long unvoiced stretch: windows with too few valid frames
    rows[:, 2] = np.where(np.arange(len(rows)) % 7 == 0, np.nan, 4.25)  # flat
    got = causal_functionals(rows, 60, 40, min_valid=3, empty_value=0.0)
    np.testing.assert_allclose(got, reference(rows, 60, 40, 3, 0.0), rtol=1e-9, atol=1e-9)
    assert np.isfinite(got).all()


@pytest.mark.parametrize("history", [0, 39, 80])
def test_matches_reference_without_gaps(history):
    """Columns with no missing frame take the complete-window path (MFCC, intensity, confidence
    after the first second): it must agree with the reference on its own, not only with the
    gap path."""
    rng = np.random.default_rng(1)
    rows = rng.standard_normal((history + 60, 3)) * [1, 10, 0.1] + [0, -50, 1]
    rows[:, 2] = rng.gamma(2.0, size=len(rows))  # skewed: skewness and quartiles asymmetric
    got = causal_functionals(rows, 60, 40, min_valid=3, empty_value=0.0)
    np.testing.assert_allclose(got, reference(rows, 60, 40, 3, 0.0), rtol=1e-7, atol=1e-7)


def test_start_of_dialog_uses_only_existing_frames():
    rows = np.arange(5.0)[:, None]
    got = causal_functionals(rows, 5, 40, min_valid=1, empty_value=-1.0).reshape(5, 11)
    np.testing.assert_allclose(got[:, 0], [0, 0.5, 1, 1.5, 2])  # mean over frames 0..t
    np.testing.assert_allclose(got[:, 5], 0)  # min
    got3 = causal_functionals(rows, 5, 40, min_valid=3, empty_value=-1.0).reshape(5, 11)
    assert (got3[:2] == -1.0).all() and (got3[2:] != -1.0).any()


def test_kurtosis_is_excess_and_skewness_is_openSMILE_s():
    """docs/features.md: kurtosis = m4 / m2^2 - 3 (openSMILE reports m4 / m2^2)."""
    two_values = np.array([0.0, 1.0] * 20)[:, None]  # m4 / m2^2 = 1
    out = causal_functionals(two_values, 1, 40, min_valid=3, empty_value=0.0)[0]
    assert out[FUNCTIONALS.index("kurtosis")] == pytest.approx(-2.0)
    assert out[FUNCTIONALS.index("skewness")] == pytest.approx(0.0)
    skewed = np.array([0.0] * 30 + [1.0] * 10)[:, None]  # p = 1/4
    out = causal_functionals(skewed, 1, 40, min_valid=3, empty_value=0.0)[0]
    p, q = 0.25, 0.75
    assert out[FUNCTIONALS.index("skewness")] == pytest.approx((q - p) / np.sqrt(p * q))
    assert out[FUNCTIONALS.index("kurtosis")] == pytest.approx((1 - 3 * p * q) / (p * q) - 3)
