"""``python -m spectramesh``: the ``spectramesh`` command line."""

import sys

from .cli import main

sys.exit(main())
