"""Generation: the planner and the parallel runner, and what a dataset folder holds while it is made.

``dataset``: the splits, one ``Slot`` per run, the shards, and their generation on joblib or Dask; ``resume``: resume,
overwrite, the clean-up of a failed generation.
"""
