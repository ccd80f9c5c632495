"""The experiments layer: the ``dyad run`` pipeline, caching by config hash, the report, sweeps.

Entry points: :func:`dyad.experiments.pipeline.run_experiment` (what ``dyad run`` calls),
:func:`dyad.experiments.report.write_report`, and ``dyad report`` (:mod:`dyad.experiments.report_cli`).
"""
