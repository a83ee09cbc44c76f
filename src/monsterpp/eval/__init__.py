"""Evaluation: benchmark metrics, the harness (``evaluate``), regions, suites and submission writers.

Imports: mvs, data, io, core.
"""
