"""``python -m shipgrid``: the command line, as the ``shipgrid`` script (:func:`.cli.main`)."""

import sys

from .cli import main

sys.exit(main())
