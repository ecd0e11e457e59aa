"""Running observation standardiser, the state preprocessor every rpt learner can put in front of its net.

The statistics are a running mean and (population) variance per observation element, merged batch by
batch with the parallel update of Chan, Golub and LeVeque: merging the statistics of two sets gives the
statistics of their union exactly, whatever the batch sizes, so ``k`` rows per call behave like ``k``
single-row calls.  Outputs are ``clip((x - mean) / sqrt(var + 1e-8), -5, 5)`` in float32.

Learners update the statistics with the observation rows they act on in training mode, and only read them
for ``predict`` (evaluation) and for bootstrap values, so evaluation never moves them.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from rpt_cli.errors import RptError

#: Added to the variance under the square root so constant features do not divide by zero.
SCALER_EPSILON = 1e-8
#: Standardised values are clipped to ``[-SCALER_CLIP, SCALER_CLIP]``.
SCALER_CLIP = 5.0


class ScalerState(NamedTuple):
    """Plain, picklable snapshot of a :class:`RunningStandardScaler`."""

    mean: npt.NDArray[np.float64]
    var: npt.NDArray[np.float64]
    n_samples: float


class RunningStandardScaler:
    """Running per-element standardiser with a parallel (Chan) mean/variance merge.

    Starts from ``count = 0`` (mean 0, variance 1 as starting values), so the first batch sets the
    statistics to exactly that batch's mean and population variance.
    """

    def __init__(self, shape: tuple[int, ...], epsilon: float = SCALER_EPSILON, clip: float = SCALER_CLIP) -> None:
        self.shape = tuple(int(s) for s in shape)
        self.epsilon = float(epsilon)
        self.clip = float(clip)
        self.mean: npt.NDArray[np.float64] = np.zeros(self.shape, dtype=np.float64)
        self.var: npt.NDArray[np.float64] = np.ones(self.shape, dtype=np.float64)
        self.count = 0.0

    def update(self, rows: npt.NDArray[Any]) -> None:
        """Merge a batch ``(k, *shape)`` of observations into the running statistics."""
        self._merge(self._as_batch(rows))

    def normalize(self, rows: npt.NDArray[Any]) -> npt.NDArray[np.float32]:
        """Standardise with the current statistics (does not update them); returns a new float32 array."""
        return self._scale(np.asarray(rows, dtype=np.float64))

    def update_and_normalize(self, rows: npt.NDArray[Any]) -> npt.NDArray[np.float32]:
        """Training-mode call: merge ``rows`` into the statistics, then standardise them with the result."""
        batch = self._as_batch(rows)
        self._merge(batch)
        return self._scale(batch)

    def _as_batch(self, rows: npt.NDArray[Any]) -> npt.NDArray[np.float64]:
        batch = np.asarray(rows, dtype=np.float64)
        if batch.shape[1:] != self.shape or batch.shape[0] == 0:
            raise RptError(
                f"normaliser got rows of shape {batch.shape}; expected (k, {', '.join(map(str, self.shape))})"
                " with k >= 1"
            )
        return batch

    def _merge(self, batch: npt.NDArray[np.float64]) -> None:
        n_b = float(batch.shape[0])
        mean_b = batch.mean(axis=0)
        var_b = batch.var(axis=0)
        n_a = self.count
        total = n_a + n_b
        delta = mean_b - self.mean
        # Chan et al.: M2 = M2_a + M2_b + delta^2 * n_a * n_b / n; with n_a = 0 this is exactly the batch.
        m2 = self.var * n_a + var_b * n_b + delta**2 * (n_a * n_b / total)
        self.mean = self.mean + delta * (n_b / total)
        self.var = m2 / total
        self.count = total

    def _scale(self, batch: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        scaled = (batch - self.mean) / np.sqrt(self.var + self.epsilon)
        np.clip(scaled, -self.clip, self.clip, out=scaled)
        return scaled.astype(np.float32)

    def get_state(self) -> ScalerState:
        """Copy of the statistics (plain numpy arrays and a float)."""
        return ScalerState(self.mean.copy(), self.var.copy(), float(self.count))

    def set_state(self, state: ScalerState | tuple[Any, Any, Any]) -> None:
        """Restore statistics produced by :meth:`get_state` (a tuple of mean, var, count also works)."""
        mean, var, count = state
        mean_a = np.array(mean, dtype=np.float64)
        var_a = np.array(var, dtype=np.float64)
        if mean_a.shape != self.shape or var_a.shape != self.shape:
            raise RptError(
                f"normaliser state has mean/var shapes {mean_a.shape}/{var_a.shape}; this learner's "
                f"observations have shape {self.shape} — the checkpoint belongs to another observation space"
            )
        self.mean, self.var, self.count = mean_a, var_a, float(count)

    def to_json(self) -> dict[str, Any]:
        """Statistics as JSON-ready lists (float repr round-trips float64 exactly)."""
        return {
            "shape": list(self.shape),
            "mean": self.mean.tolist(),
            "var": self.var.tolist(),
            "count": self.count,
            "epsilon": self.epsilon,
            "clip": self.clip,
            "formula": "clip((x - mean) / sqrt(var + epsilon), -clip, clip)",
        }
