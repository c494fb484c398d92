"""Reports: the HTML builder, the run report and its sections, and the figures."""
