"""``python -m spectramesh.fuzz``: run the fuzzer; exit 0 when no case failed."""

import sys

from .driver import main

sys.exit(main())
