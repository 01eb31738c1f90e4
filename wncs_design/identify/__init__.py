"""Identification of the joint model (31) from I/O logs, and excitation signals.

- ``joint``: model (31), its exact ZOH sampling (5), sampled simulation, the output-error residual.
- ``arx``: the ARX / Steiglitz-McBride start and its continuous (a1, a2).
- ``fit``: the output-error fit (casadi + IPOPT, scipy), residual tests, ``identify`` -> ``IdentResult``.
- ``spec_io``: the logs a spec names, ``identify_spec``, the identified spec copy with provenance.
- ``excite``: excitation signals (PRBS, chirp, steps) and simulated I/O logs of a spec's plant.
"""
