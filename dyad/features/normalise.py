"""Feature standardisation fitted on the training fold only, saved with every model."""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np


class Standardizer:
    """Per-dimension ``(x - mean) / scale``; ``scale = max(std, min_std)``.

    Fit it on the training fold only (``partial_fit`` streams through memmapped data), save
    ``state_dict()`` with the trained model, and rebuild it with ``from_state_dict`` at
    inference. The state dict holds plain floats and lists, so it survives
    ``torch.save``/``torch.load(weights_only=True)`` and JSON.

    Args:
        min_std: floor of the scale (a constant training column is only centred).
        chunk_rows: rows per pass when fitting (memory knob).

    Examples:
        >>> x = np.array([[0.0, 1.0], [2.0, 1.0]])
        >>> s = Standardizer().fit(x)
        >>> s.transform(x).tolist()
        [[-1.0, 0.0], [1.0, 0.0]]
        >>> Standardizer.from_state_dict(s.state_dict()).mean.tolist()
        [1.0, 1.0]
    """

    def __init__(self, min_std: float = 1e-6, chunk_rows: int = 65536) -> None:
        self.min_std = float(min_std)
        self.chunk_rows = int(chunk_rows)
        self.n_samples = 0
        self.mean: np.ndarray | None = None
        self._m2: np.ndarray | None = None

    @staticmethod
    def _as_numpy(x: Any) -> np.ndarray:
        if hasattr(x, "detach"):  # torch tensor
            x = x.detach().cpu().numpy()
        arr = np.asarray(x)
        if arr.ndim != 2:
            raise ValueError(f"Standardizer expects (N, D) features, got shape {arr.shape}")
        return arr

    def partial_fit(self, x: Any) -> "Standardizer":
        """Add rows to the running mean/variance (Chan et al.'s parallel update, float64)."""
        arr = self._as_numpy(x)
        for start in range(0, len(arr), self.chunk_rows):
            chunk = np.asarray(arr[start : start + self.chunk_rows], dtype=np.float64)
            if not np.isfinite(chunk).all():
                bad = int(np.argwhere(~np.isfinite(chunk))[0, 0]) + start
                raise ValueError(f"Standardizer.fit: non-finite value in row {bad}")
            n_b = len(chunk)
            mean_b = chunk.mean(axis=0)
            m2_b = ((chunk - mean_b) ** 2).sum(axis=0)
            if self.mean is None:
                self.mean, self._m2, self.n_samples = mean_b, m2_b, n_b
                continue
            if chunk.shape[1] != self.mean.shape[0]:
                raise ValueError(f"Standardizer: got {chunk.shape[1]} dims, fitted on {self.mean.shape[0]}")
            n = self.n_samples + n_b
            delta = mean_b - self.mean
            self.mean = self.mean + delta * (n_b / n)
            self._m2 = self._m2 + m2_b + delta**2 * (self.n_samples * n_b / n)
            self.n_samples = n
        return self

    def fit(self, x: Any) -> "Standardizer":
        """Fit on the training rows ``x`` (N, D); replaces any previous fit."""
        self.n_samples, self.mean, self._m2 = 0, None, None
        self.partial_fit(x)
        if self.mean is None:
            raise ValueError("Standardizer.fit: no rows")
        return self

    @property
    def std(self) -> np.ndarray:
        self._check()
        return np.sqrt(self._m2 / max(self.n_samples, 1))

    @property
    def scale(self) -> np.ndarray:
        return np.maximum(self.std, self.min_std)

    def _check(self) -> None:
        if self.mean is None:
            raise RuntimeError("Standardizer is not fitted: call fit() on the training fold first")

    def transform(self, x: Any) -> Any:
        """Standardise; numpy in -> float32 numpy out, torch in -> torch out (same dtype/device)."""
        self._check()
        if hasattr(x, "detach"):
            import torch

            mean = torch.as_tensor(self.mean, dtype=x.dtype, device=x.device)
            scale = torch.as_tensor(self.scale, dtype=x.dtype, device=x.device)
            return (x - mean) / scale
        arr = np.asarray(x)
        return ((arr - self.mean) / self.scale).astype(np.float32)

    def inverse_transform(self, z: Any) -> Any:
        self._check()
        if hasattr(z, "detach"):
            import torch

            return z * torch.as_tensor(self.scale, dtype=z.dtype, device=z.device) + torch.as_tensor(
                self.mean, dtype=z.dtype, device=z.device
            )
        return (np.asarray(z) * self.scale + self.mean).astype(np.float32)

    def state_dict(self) -> dict[str, Any]:
        self._check()
        return {
            "mean": [float(v) for v in self.mean],
            "m2": [float(v) for v in self._m2],
            "n_samples": int(self.n_samples),
            "min_std": self.min_std,
        }

    @classmethod
    def from_state_dict(cls, d: Mapping[str, Any]) -> "Standardizer":
        def arr(v: Any) -> np.ndarray:
            if hasattr(v, "detach"):
                v = v.detach().cpu().numpy()
            return np.asarray(v, dtype=np.float64)

        s = cls(min_std=float(d["min_std"]))
        s.mean, s._m2, s.n_samples = arr(d["mean"]), arr(d["m2"]), int(d["n_samples"])
        return s
