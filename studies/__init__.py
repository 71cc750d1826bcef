"""Studies: parameter sweeps of whole missions and the reproduction of the lab report.

- :mod:`quadopt.studies.spec`: a TOML study spec -> a validated :class:`~quadopt.studies.spec.StudySpec` -> its runs.
- :mod:`quadopt.studies.runner`: runs them on a process pool or a Dask cluster, resumably, one record per run.
- :mod:`quadopt.studies.records`: the records and their storage (SQLite in WAL mode).
- :mod:`quadopt.studies.report_stats`: the findings of a study folder (comparisons, trends, figure data).
- :mod:`quadopt.studies.report`, :mod:`quadopt.studies.report_figures`: ``quadopt study report``:
  runs.csv, summary.md, figures.
- :mod:`quadopt.studies.lab_report`: ``quadopt report``: the lab report's figures and tables from
  simulation (findings, extension, render and figures in the ``lab_report_*`` modules).
- :mod:`quadopt.studies.hardware`: the hardware-like plant, with its reasons.
- :mod:`quadopt.studies.cli`: the ``study`` and ``report`` commands (entry point ``quadopt.commands``).

Shipped specs (``quadopt study list``): ``margin_vs_accel``, ``generator_comparison``,
``planner_comparison``, ``controller_comparison``, ``latency``. studies imports quadopt; quadopt
never imports studies.
"""
