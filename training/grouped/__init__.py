"""Seed-grouped training: G independent models ("members", one per seed) stacked on a leading member axis.

Every layer here holds the parameters of G ordinary layers stacked on a first axis of size G and takes inputs
``(G, B, ...)`` (batch-first, member axis first): member g's output depends only on member g's input and weights,
so one op does the work of G and the per-op overhead (Python, dispatch, autograd) is paid once for G models.
``from_modules`` stacks G ordinary layers (a member's initialisation is exactly the ordinary layer's) and
``member(g)`` gives an ordinary layer holding a copy of member g's weights (checkpoints, inference, efficiency
measures; building it leaves torch's random generators as they were).

:func:`fit_group` trains such a model like ``training.pieces.fit`` with per-member early stopping. The loss to
backpropagate is the sum over members of each member's own mean loss: member g's gradient is then exactly its own
loss's gradient, and Adam (elementwise) keeps the members independent, so a group of seeds [0, 1, 2] ends with the
weights, up to floating-point order, of three groups of one seed each. Gradient clipping, where a study clips,
must be per member.

Pooling, ReLU or a mean act on ``(G, B, ...)`` directly (reshape to ``(G * B, ...)`` where a torch op needs it).
"""

from training.grouped.fit import fit_group
from training.grouped.layers import (
    GroupedBatchNorm1d,
    GroupedConv1d,
    GroupedDropout,
    GroupedGRU,
    GroupedLinear,
    GroupedLSTM,
    member_state,
)

__all__ = ["GroupedBatchNorm1d", "GroupedConv1d", "GroupedDropout", "GroupedGRU", "GroupedLSTM", "GroupedLinear",
           "fit_group", "member_state"]
