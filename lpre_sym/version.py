"""The package's version, at the bottom of the layers (the FMUs, the CLI and the cache keys read it)."""

__version__ = "0.1.0"
