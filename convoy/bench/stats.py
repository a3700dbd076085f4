"""The one percentile of every benchmark.

``percentile(values, q)`` is numpy's default (linear interpolation between the two nearest ranks,
``numpy.percentile(..., method="linear")``), the definition behind the README's renderer and
detector figures. An empty list gives NaN. (Before ``convoy.bench`` the transport and agent benches
took a nearest-rank value instead, one rounding the rank and one the ceiling of ``q·n``; on their
hundreds to thousands of samples the figures differ by well under the run-to-run spread.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def percentile(values: Sequence[float] | np.ndarray, q: float) -> float:
    """The ``q``-th percentile (0–100) of ``values``, linearly interpolated; NaN when there are none."""
    if len(values) == 0:
        return float("nan")
    return float(np.percentile(np.asarray(values, dtype=float), q))
