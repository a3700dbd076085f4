"""convoy.cli: the ``convoy`` command (:mod:`convoy.cli.main`).

Importing it first caps OpenBLAS (numpy's and scipy's) at one thread unless the user set
``OPENBLAS_NUM_THREADS``. convoy's own numpy and scipy work is on small arrays (the tracker's 12-state
filter, the renderer's per-pixel planes), where BLAS threads gain nothing, and beside a busy core they
spin and wait: the tracker's update measured p99 64-72 ms, max 110 ms, with both cores busy, against
p99 8-9 ms with one BLAS thread. The heavy numerics keep their own settings (``detector.threads`` for
ONNX Runtime and torch, ``--threads`` for training). It has to happen before numpy is first imported,
hence here, the package every ``convoy`` command goes through.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
