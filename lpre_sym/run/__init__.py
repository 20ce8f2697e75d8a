"""Runs: :func:`lpre_sym.simulate`, :func:`lpre_sym.sweep` (with its kernel and executors), the inflation check."""
