"""Tables of the exact Poisson sampler by inversion (:func:`daynight_aug.functional.noise.poisson`).

numpy and scipy only: the torch path (:mod:`.noise`) and the fused CPU kernel (:mod:`.cpu`)
read the same tables.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy import stats

from ..constants import SHIFT_TERMS, TABLE_LAMBDA_STEP, UNIFORM_BITS, UNIFORM_FLOOR

# u bins of the bracketing table of the exact Poisson sampler (see ``poisson``; its lambda step
# is ``constants.TABLE_LAMBDA_STEP``).
TABLE_U_BINS = 2048
# Bracket width (counts) the sync-free finish's first window covers (98 % of ambiguous cells).
NARROW_SPAN = 4


@functools.lru_cache(maxsize=8)
def poisson_table_arrays(threshold: float, u_bins: int = TABLE_U_BINS) -> tuple[np.ndarray, np.ndarray, dict]:
    """Tables for exact Poisson inversion below ``threshold`` (numpy, built once per threshold).

    With ``lam_j = j * step``, the bin edges ``u_m = m / M`` (``M = u_bins``; ``u_0`` the smallest uniform
    ``2**-25``, ``u_M`` the largest, ``1 - 2**-24``: see :func:`daynight_aug._rng.uniform`) and
    ``X(u, lam) = min{k : F(k; lam) > u}``:

    * ``code[j, m]``, int16: ``X(u_m, lam_j)`` when it equals ``X(u_{m+1}, lam_{j+1})`` (then every
      ``(u, lam)`` in the cell has that value, since ``X`` is non-decreasing in both), else
      ``-1 - X(u_m, lam_j)`` (negative: the cell is ambiguous, its lower bracket encoded).
    * ``cdf[j, c] = F(c - 7; lam_j)``, float64: the CDF with ``SHIFT_TERMS`` leading zeros, so
      ``F(k - i)`` for ``i <= SHIFT_TERMS`` is a plain lookup.
    * ``brackets``: for the sync-free finish, ``span`` (the largest ``X(u_{m+1}, lam_{j+1}) -
      X(u_m, lam_j)`` of an ambiguous cell: how far a finish steps up), ``ambiguous`` (the
      largest share of ambiguous cells in a row, which bounds the expected share of ambiguous
      elements of any image) and ``wide`` (the same for cells spanning more than
      :data:`NARROW_SPAN`).

    ``F`` is scipy's Poisson CDF in float64.
    """
    rows = _table_rows(threshold)
    lam = np.arange(rows) * TABLE_LAMBDA_STEP
    k_max = int(threshold + 12 * math.sqrt(threshold) + 40)
    cdf = stats.poisson.cdf(np.arange(k_max)[None, :], lam[:, None])
    edges = np.arange(u_bins + 1) / u_bins
    edges[0], edges[-1] = UNIFORM_FLOOR, 1.0 - 2.0**-UNIFORM_BITS
    inverse = np.stack([np.searchsorted(row, edges, side="right") for row in cdf])
    lower, upper = inverse[:-1, :-1], inverse[1:, 1:]
    ambiguous = lower != upper
    code = np.where(ambiguous, -1 - lower, lower).astype(np.int16)
    spans = np.where(ambiguous, upper - lower, 0)
    brackets = {
        "span": int(spans.max()),
        "ambiguous": float(ambiguous.mean(axis=1).max()),
        "wide": float((spans > NARROW_SPAN).mean(axis=1).max()),
    }
    padded = np.pad(cdf[:-1], ((0, 0), (SHIFT_TERMS, 0)))
    return code, padded, brackets


def largest_count(threshold: float) -> int:
    """The largest count (and lower bracket) a code table of :func:`poisson_table_arrays` at
    ``threshold`` holds: ``X(u, lam)`` at the largest uniform and the largest tabulated mean
    (``X`` is non-decreasing in both), one more than scipy's quantile there for safety."""
    largest_mean = (_table_rows(threshold) - 1) * TABLE_LAMBDA_STEP
    return int(stats.poisson.ppf(1.0 - 2.0**-UNIFORM_BITS, largest_mean)) + 1


def _table_rows(threshold: float) -> int:
    """Rows ``lam_j = j * step`` of the CDF behind the tables at ``threshold``: past it by two."""
    return int(math.ceil(threshold / TABLE_LAMBDA_STEP)) + 2
