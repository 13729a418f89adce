"""Functional and point maps: the energy solve, conversions, refinement, transfer and evaluation (§6-§8)."""
