"""Constraints of a graph of constraints: the base class, the registry and the primitives."""

from goc_framework.model.constraints.base import AGENT_DIM, POINT_DIM, Arg, Constraint, Operand
from goc_framework.model.constraints.primitives import (
    Above,
    Apart,
    At,
    Distance,
    Grasp,
    Height,
    Hold,
    Reach,
    ReachHole,
    Release,
    Tilt,
)
from goc_framework.model.constraints.registry import (
    CONSTRAINT_TYPES,
    constraint_table,
    is_affine,
    register,
)

__all__ = [
    "AGENT_DIM",
    "CONSTRAINT_TYPES",
    "POINT_DIM",
    "Above",
    "Apart",
    "Arg",
    "At",
    "Constraint",
    "Distance",
    "Grasp",
    "Height",
    "Hold",
    "Operand",
    "Reach",
    "ReachHole",
    "Release",
    "Tilt",
    "constraint_table",
    "is_affine",
    "register",
]
