"""The 11 functionals over a causal window, vectorised over frames and descriptors.

For each output frame the window is that frame and the ``L - 1`` before it. Invalid entries
(NaN: unvoiced pitch, frames before the dialog start) are left out; a descriptor with fewer
than ``min_valid`` valid entries in a window gets ``empty_value`` for all 11 functionals, so
the output never holds a NaN.

Definitions (population moments, as openSMILE): ``std`` = sqrt(m2); ``skewness`` = m3 /
m2^1.5; ``kurtosis`` = m4 / m2^2 - 3 (excess); both are 0 for a flat window. Quartiles and
median interpolate linearly between order statistics (numpy's default ``linear`` method);
``range`` = max - min; ``iqr`` = q3 - q1.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from dyad.features.names import FUNCTIONALS

N_FUNCTIONALS = len(FUNCTIONALS)

#: A window whose std is below this fraction of (1 + |mean|) counts as flat: its skewness and
#: kurtosis are defined as 0 instead of a ratio of round-off errors.
_FLAT_RTOL = 1e-9


def causal_functionals(
    rows: np.ndarray, n: int, length: int, *, min_valid: int, empty_value: float
) -> np.ndarray:
    """Functionals of the last ``n`` rows of ``rows`` over windows of ``length`` rows.

    Args:
        rows: ``(m + n, D)`` descriptors, NaN = invalid; the ``m`` leading rows (``m`` may be
            smaller than ``length - 1`` at the start of a dialog) are the history.
        n: number of output frames (the last ``n`` rows).
        length: window length in frames (the current one included).
        min_valid: minimum valid entries for defined functionals.
        empty_value: value of all functionals of a window with too few valid entries.

    Returns:
        float64 ``(n, D * 11)``, descriptor-major (column ``11 * d + j``).

    Examples:
        >>> x = np.arange(5.0)[:, None]
        >>> out = causal_functionals(x, 5, 3, min_valid=1, empty_value=0.0)
        >>> out[-1, :3].tolist(), out[-1, 4:7].tolist()
        ([3.0, 0.816496580927726, 0.0], [2.0, 2.0, 4.0])
    """
    d = rows.shape[1]
    if n == 0:
        return np.zeros((0, d * N_FUNCTIONALS))
    need = n + length - 1
    rows = np.asarray(rows[-need:], dtype=np.float64)
    pad = need - len(rows)
    if pad > 0:
        rows = np.concatenate([np.full((pad, d), np.nan), rows], axis=0)
        if n > pad:
            # Only the first `pad` outputs (the dialog's first second) see the padding; the
            # rest can take the complete-window path where a column has no gaps.
            head = _summarise(rows[: pad + length - 1], pad, length, min_valid, empty_value)
            tail = _summarise(rows[pad:], n - pad, length, min_valid, empty_value)
            return np.concatenate([head, tail], axis=0)
    return _summarise(rows, n, length, min_valid, empty_value)


def _summarise(rows: np.ndarray, n: int, length: int, min_valid: int, empty_value: float) -> np.ndarray:
    """:func:`causal_functionals` on exactly ``n + length - 1`` rows."""
    d = rows.shape[1]
    win = sliding_window_view(rows, length, axis=0)  # (n, D, L) view
    gaps = np.isnan(rows).any(axis=0)
    out = np.empty((n, d, N_FUNCTIONALS))
    # Each group is materialised once (fancy indexing copies) and then sorted in place.
    if gaps.all():
        out[:] = _with_gaps(win.copy(), min_valid, empty_value)
    elif not gaps.any():
        out[:] = _complete(win.copy())
    else:
        out[:, gaps] = _with_gaps(win[:, gaps], min_valid, empty_value)
        out[:, ~gaps] = _complete(win[:, ~gaps])
    return out.reshape(n, d * N_FUNCTIONALS)


def _shape_stats(mean: np.ndarray, m2: np.ndarray, m3: np.ndarray, m4: np.ndarray) -> tuple[np.ndarray, ...]:
    std = np.sqrt(m2)
    flat = std <= _FLAT_RTOL * (1.0 + np.abs(mean))
    m2_safe = np.where(flat, 1.0, m2)
    skew = np.where(flat, 0.0, m3 / m2_safe**1.5)
    kurt = np.where(flat, 0.0, m4 / (m2_safe * m2_safe) - 3.0)
    return std, skew, kurt


def _central_sums(dev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sums of dev^2, dev^3, dev^4 over the last axis (einsum: no temporaries per power)."""
    dev2 = dev * dev
    return (
        dev2.sum(axis=-1),
        np.einsum("...i,...i->...", dev2, dev),
        np.einsum("...i,...i->...", dev2, dev2),
    )


def _complete(win: np.ndarray) -> np.ndarray:
    """(Sorts ``win`` in place.) Windows without invalid entries (the common case after the first second): fixed
    quantile positions, no masking. Same arithmetic as :func:`_with_gaps` on full windows."""
    length = win.shape[-1]
    win.sort(axis=-1)
    ordered = win
    mean = ordered.sum(axis=-1) / length
    dev = ordered - mean[..., None]
    m2, m3, m4 = (m / length for m in _central_sums(dev))
    std, skew, kurt = _shape_stats(mean, m2, m3, m4)
    lo, hi = ordered[..., 0], ordered[..., -1]

    def quantile(q: float) -> np.ndarray:
        pos = q * (length - 1)
        below = int(np.floor(pos))
        above = min(below + 1, length - 1)
        a = ordered[..., below]
        return a + (pos - below) * (ordered[..., above] - a)

    q1, med, q3 = quantile(0.25), quantile(0.5), quantile(0.75)
    return np.stack([mean, std, skew, kurt, hi - lo, lo, hi, q1, q3, med, q3 - q1], axis=-1)


def _with_gaps(win: np.ndarray, min_valid: int, empty_value: float) -> np.ndarray:
    """(Sorts ``win`` in place.) Windows with invalid (NaN) entries: statistics over the valid ones only."""
    # NaN sorts last, so the valid values are the first `count` of each sorted window.
    win.sort(axis=-1)
    ordered = win
    valid = ~np.isnan(ordered)
    count = valid.sum(axis=-1)
    safe_count = np.maximum(count, 1)
    filled = np.where(valid, ordered, 0.0)
    mean = filled.sum(axis=-1) / safe_count
    dev = np.where(valid, ordered - mean[..., None], 0.0)
    m2, m3, m4 = (m / safe_count for m in _central_sums(dev))
    std, skew, kurt = _shape_stats(mean, m2, m3, m4)
    last = safe_count - 1
    lo = ordered[..., 0]
    hi = np.take_along_axis(ordered, last[..., None], axis=-1)[..., 0]

    def quantile(q: float) -> np.ndarray:
        pos = q * last
        below = np.floor(pos).astype(np.int64)
        above = np.minimum(below + 1, last)
        a = np.take_along_axis(ordered, below[..., None], axis=-1)[..., 0]
        b = np.take_along_axis(ordered, above[..., None], axis=-1)[..., 0]
        return a + (pos - below) * (b - a)

    q1, med, q3 = quantile(0.25), quantile(0.5), quantile(0.75)
    out = np.stack([mean, std, skew, kurt, hi - lo, lo, hi, q1, q3, med, q3 - q1], axis=-1)
    out[count < min_valid] = empty_value
    return out
