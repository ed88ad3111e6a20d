"""``python -m orthosis``: the same as the ``orthosis`` command."""

import sys

from orthosis.cli import main

sys.exit(main())
