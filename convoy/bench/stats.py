"""The one percentile of every benchmark: numpy's linear interpolation (``numpy.percentile``'s default).

It is the definition behind the README's renderer and detector figures; the transport and agent
benches took nearest-rank values before (a difference well inside their run-to-run spread).
"""

from __future__ import annotations

import numpy as np


def percentile(values, q: float) -> float:
    """The ``q``-th percentile (0–100) of ``values``, linearly interpolated; NaN when there are none."""
    return float(np.percentile(np.asarray(values, dtype=float), q)) if len(values) else float("nan")
