"""Shared test configuration for bayes_tactile.

Hypothesis runs without an example database and keeps its caches in the system's
temporary directory, so a test run writes nothing into the working directory. There
are no per-example deadlines (timings on a loaded machine are not what these tests
check); each property test sets its own modest ``max_examples``.
"""

import tempfile
from pathlib import Path

from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

set_hypothesis_home_dir(Path(tempfile.gettempdir()) / "bayes_tactile-hypothesis")
settings.register_profile("bayes_tactile", database=None, deadline=None)
settings.load_profile("bayes_tactile")


def pytest_collection_modifyitems(config, items):
    """The files holding slow tests first, each file's tests in their own order.

    ``make test`` runs the files on two workers (``--dist loadfile
    --no-loadscope-reorder``), which take the files in this order as they become free:
    the long statistical files start at once instead of last, so the two workers end
    together.
    """
    slow_files = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow_files)
