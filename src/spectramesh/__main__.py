"""``python -m spectramesh``: the ``spectramesh`` command line."""

import sys

from .cli.commands import main

sys.exit(main())
