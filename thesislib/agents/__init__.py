"""Controllers for Chapter 5: PEARL (:mod:`.pearl`) and the baselines (:mod:`.baselines`)."""
