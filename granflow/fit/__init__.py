"""The `granflow fit` stage: Eq. 3 zones of a profile, mu_rel from the band model, and the
scaling laws of a series of profiles."""
