"""convoy: underwater multi-robot convoying by visual tracking-by-detection, distributed over Zenoh.

Sub-packages by responsibility (each importable without the others' heavy dependencies):
``wire`` (messages and keys), ``transport`` (Zenoh sessions), ``membership`` (roster and
predecessor choice), ``perception`` (detectors and trackers), ``control`` (servo), ``agent``
(pipeline and node), ``sim`` (dynamics, currents, renderer, world), ``data`` (datasets),
``train``, ``eval``, ``shore`` and ``cli``.
"""

__version__ = "0.1.0"
