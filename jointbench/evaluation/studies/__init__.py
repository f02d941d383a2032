"""Studies: the study config, its plan of units, the executors that run them, resume,
and the collection of unit results into the study's tables."""
