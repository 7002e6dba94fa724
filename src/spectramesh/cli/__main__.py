"""``python -m spectramesh.cli``: the ``spectramesh`` command line."""

import sys

from .commands import main

sys.exit(main())
