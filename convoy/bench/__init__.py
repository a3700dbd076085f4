"""Benchmarks run by ``convoy bench TARGET``, one module each with ``add_arguments(parser)`` and ``run(args)``.

They print figures (percentiles from :mod:`convoy.bench.stats`); they are not tests.
"""
