"""LTI building blocks: plant and ZOH, the two-DOF servo, Kalman, the spectra of Phi."""
