"""Sphinx configuration of the bayes_tactile documentation (``make docs``).

The build is offline: no intersphinx, no remote images, and the link check after it
(``docs/check_links.py``) reads only the built HTML. Generated pages (the CLI
reference, the executed tutorial) are written at build time into folders that git
ignores, so they cannot drift from the code.
"""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(HERE / "_ext"))
os.environ.setdefault("MPLBACKEND", "Agg")
# A quiet build: matplotlib's PDF backend subsets fonts through fontTools, which logs
# every table it prunes at INFO.
logging.getLogger("fontTools").setLevel(logging.WARNING)

import bayes_tactile  # noqa: E402

project = "bayes_tactile"
author = "the bayes_tactile authors"
copyright = "the bayes_tactile authors"  # noqa: A001 - Sphinx's name
release = version = bayes_tactile.__version__

extensions = [
    "myst_parser",
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "cli_reference",
    "reexports",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
# docs/examples holds the tutorial sources; sphinx-gallery renders them into tutorial/.
exclude_patterns = ["_build", "examples"]
suppress_warnings: list[str] = []

# Every Python cross-reference must resolve (``make docs`` runs with -n -W): a renamed
# function breaks the build. The build is offline, so there is no intersphinx; names
# of other projects are written as links to them but cannot resolve, and only those
# namespaces are exempt.
nitpicky = True
nitpick_ignore_regex = [
    (
        r"py:.*",
        r"(abc|tomllib|concurrent|os|pathlib|argparse|dataclasses|numpy|scipy"
        r"|emcee|arviz|h5py|xarray|dask|distributed|matplotlib|corner)(\..*)?",
    ),
]

# MyST: heading anchors so that pages can link to a section (page.md#section).
myst_enable_extensions = ["colon_fence", "deflist", "dollarmath"]
myst_heading_anchors = 3

# API from the docstrings (numpydoc format). Members are documented where they live;
# class members are listed by autodoc, not by numpydoc's autosummary tables.
autodoc_default_options = {
    "members": True,
    "undoc-members": False,
    "show-inheritance": False,
    "special-members": "__call__",
}
autodoc_member_order = "bysource"
autodoc_typehints = "none"  # numpydoc's Parameters sections carry types and units
numpydoc_show_class_members = False
numpydoc_validation_checks: set[str] = set()
numpydoc_xref_param_type = False

# The tutorial: scripts in docs/examples are run at every build; an example that
# raises fails the build (abort_on_example_error), so its output is always current.
sphinx_gallery_conf = {
    "examples_dirs": ["examples"],
    "gallery_dirs": ["tutorial"],
    "filename_pattern": r"/plot_",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "download_all_examples": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "matplotlib_animations": False,
    "show_memory": False,
    "show_signature": False,
    "backreferences_dir": None,
    "reset_modules": ("matplotlib",),
    "plot_gallery": "True",
    # The computation-times pages load jQuery and DataTables from CDNs; the site is offline.
    "write_computation_times": False,
}

html_theme = "furo"
html_title = f"bayes_tactile {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_copy_source = False
# Figures of the README are reused from docs/figures.
html_extra_path: list[str] = []
