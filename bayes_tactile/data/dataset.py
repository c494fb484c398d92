"""Measured datasets: the CSV format, the :class:`Dataset` it becomes, and its checks.

A re-export of the modules that hold them, for the importers of this path:

* :mod:`.measurements`: :class:`Dataset`, :class:`DataError`, :func:`dataset_from_arrays`;
* :mod:`.csv_reader`: the CSV format (described there) and :func:`load_dataset`;
* :mod:`.design_checks`: :func:`check_domain`, :func:`check_sign`,
  :func:`check_against_design`.
"""

from bayes_tactile.data.csv_reader import BUILTIN_DATASETS, MAX_BYTES, load_dataset
from bayes_tactile.data.design_checks import check_against_design, check_domain, check_sign
from bayes_tactile.data.measurements import LABEL_COLUMNS, DataError, Dataset, dataset_from_arrays

__all__ = [
    "Dataset",
    "DataError",
    "load_dataset",
    "dataset_from_arrays",
    "check_domain",
    "check_sign",
    "check_against_design",
    "BUILTIN_DATASETS",
    "LABEL_COLUMNS",
    "MAX_BYTES",
]
