"""Margins of a gain file: (d, H) sweeps and the CI check."""
