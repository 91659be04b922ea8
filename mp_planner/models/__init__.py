"""Prediction networks: MultiPath and its baselines (config, network, losses, checkpoints).

Importing the package registers every model kind of :mod:`.kinds` (the registry, with one
module per kind), so that any of its modules finds them all; :data:`MODEL_KINDS` names them.
"""

# registration order is MODEL_KINDS' order: the mixture kinds, then the CVAE
from mp_planner.models.kinds import KINDS, mixture  # noqa: F401

# isort: split
from mp_planner.models.kinds import cvae  # noqa: F401

MODEL_KINDS: tuple[str, ...] = tuple(KINDS)
"""Every model kind's name, in registration order."""

__all__ = ["MODEL_KINDS"]
