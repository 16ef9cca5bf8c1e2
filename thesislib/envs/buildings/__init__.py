"""EnergyPlus building environments of Chapter 5 (reward and carbon signal so far)."""
