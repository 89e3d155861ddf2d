"""Comparing runs: what ``rlgrad report`` computes, and the benchmarks with it.

- :mod:`~rlgrad.analysis.stats`: the statistics and curve math, pure functions of numbers (numpy only).
- :mod:`~rlgrad.analysis.runs`: run directories found, loaded, grouped into experiments and named.
- :mod:`~rlgrad.analysis.render`: the report, one object rendered to stdout, ``report.md`` and ``report.csv``.
- :mod:`~rlgrad.analysis.plot`: the learning-curve figure (matplotlib, imported only to draw).

The package imports none of its modules itself: a caller pays only for what it imports.
"""
