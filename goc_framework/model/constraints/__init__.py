"""Constraints of a graph of constraints: the base class and the primitive library."""

from goc_framework.model.constraints.base import AGENT_DIM, POINT_DIM, Constraint, Operand
from goc_framework.model.constraints.primitives import (
    CONSTRAINT_TYPES,
    Above,
    Apart,
    At,
    Distance,
    Grasp,
    Height,
    Hold,
    Reach,
    Release,
    Tilt,
)

__all__ = [
    "AGENT_DIM",
    "CONSTRAINT_TYPES",
    "POINT_DIM",
    "Above",
    "Apart",
    "At",
    "Constraint",
    "Distance",
    "Grasp",
    "Height",
    "Hold",
    "Operand",
    "Reach",
    "Release",
    "Tilt",
]
