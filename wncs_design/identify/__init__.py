"""Identification of the joint model (31) from I/O logs, and excitation signals."""
