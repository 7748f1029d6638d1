"""What `granflow fit` infers beyond Eq. 3: mu_rel from band-model tables with intervals
(mu_rel.py) and the scaling laws of a series (series.py); the stage is granflow.stages.fit."""
