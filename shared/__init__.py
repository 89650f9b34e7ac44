"""humanav shared library: one module per block of the paper."""
