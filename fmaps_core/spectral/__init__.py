"""Laplace-Beltrami operators, their eigenbases, spectral descriptors and functional operators (§5)."""
