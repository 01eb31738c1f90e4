"""spec -> GainSet: the delay-robust synthesis, G tuning, nominal design, import."""
