"""What the user gets back: transients, sweeps, mode tables, operating points, frequency responses."""
