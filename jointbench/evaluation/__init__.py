"""The evaluation harness, in rooms by role (each imports only the rooms listed before it):

* ``tables``: the small long-form table type every room shares;
* :mod:`.scoring`: alignment in time, error metrics, statistics (pure functions);
* :mod:`.data`: readers of recordings and the synthetic trial generator;
* :mod:`.training`: what estimators learn from data (noise models);
* :mod:`.studies`: study config, plan, units, executors, resume, result tables;
* :mod:`.reporting`: figures, report, exports, provenance (reads tables, draws);
* ``benchmark``: speed of the estimators (``jointbench bench``).
"""
