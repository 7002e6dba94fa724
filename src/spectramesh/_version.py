"""The package version, in a leaf module every layer may import (no cycle through the root)."""

__version__ = "0.1.0"
