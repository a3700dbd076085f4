"""Benchmarks: each module measures one part and returns its figures as a dict (or a list of rows).

``convoy bench TARGET`` (``convoy/cli/bench.py``) runs them: ``transport`` (state hop between
processes), ``render`` (the simulator's renderer), ``detect`` (every network and backend),
``agent`` (one agent step) and ``tracker`` (the box tracker on real diver trajectories). Each
module exposes ``add_arguments(parser)`` and ``run(args)``. Latency percentiles all come from
:mod:`convoy.bench.stats`. They print figures; they are not tests.
"""
