"""The TX60's lab: what is drawn from the model but not needed to make data (the data path never imports it).

- ``figure``: the paper's Fig. 2-4 for one drawn trajectory (``python -m generators.staubli_tx60``);
- ``tracking``: a preset's tool error, saturation and speed (``python -m generators.staubli_tx60.lab.tracking``).
"""
