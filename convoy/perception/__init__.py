"""Perception: from a camera image to boxes (detectors) and from boxes to a track (trackers).

Each module has one job and imports only those below it: ``registry`` (names → modules, read
lazily) ← ``settings`` ← ``models/`` (torch networks, weights files; ``region`` is numpy-only) ←
``backends`` (torch and ONNX Runtime engines, ONNX export) ← ``detector`` (the interface, decoding,
the network detectors, ``create``) ← ``rrolo_detector``, ``mdpm``, ``model_free``; ``tracker``
stands beside them. Only the networks in ``models/`` and ``rrolo_detector`` import torch at the top,
and nothing imports them before a torch detector is built.
"""
