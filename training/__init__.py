"""Training code of the studies; reads shards only through ``dtsim.shards`` and never imports mujoco."""
