"""Delays (paper 1): rational approximants of e^(−sτ) as data, and their graph-level replacement."""
