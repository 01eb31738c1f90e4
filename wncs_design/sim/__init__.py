"""Closed-loop simulation, Monte Carlo and hardware-in-the-loop over UDP."""
