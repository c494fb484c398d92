"""``python -m bayes_tactile.cli``."""

import sys

from bayes_tactile.cli.app import main

sys.exit(main())
