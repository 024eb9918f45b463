"""Training code of the studies; reads shards only through ``dtsim.storage.shards`` and never imports mujoco."""
