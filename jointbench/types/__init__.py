"""Contract types shared by every layer, below ``models`` and ``estimators``.

* :mod:`.layout`: the model's vocabulary: joint, DOF, point and segment names and sizes.
* :mod:`.sensors`: sensor layouts (a tracker's joint set and its map onto the model).
* :mod:`.recordings`: trials as read from disk (sensor stream, gold standard, metadata).
* :mod:`.contract`: what an estimator consumes and returns (``Frame``, ``Observations``,
  ``Estimate``, ``Trajectory``).

Nothing here imports from the rest of jointbench.
"""
