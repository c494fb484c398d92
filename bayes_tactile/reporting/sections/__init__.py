"""The sections of the run report, one module each (see :mod:`bayes_tactile.reporting.report`).

:mod:`.common` holds the shared :class:`~.common.ReportContext` and formatting.
"""
