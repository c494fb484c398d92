"""``python -m bayes_tactile``: the ``bayes-tactile`` command line."""

import sys

from bayes_tactile.cli.app import main

sys.exit(main())
