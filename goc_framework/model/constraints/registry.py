"""The registry of constraint types: one registration per class.

A constraint class carries its own registration as class attributes (see
:class:`~goc_framework.model.constraints.base.Constraint`: ``type_name``, ``summary``,
``args``, ``affine``, ``agent_only``, ``edge_only``) and enters :data:`CONSTRAINT_TYPES`
through the :func:`register` decorator. Everything else derives from it: the task-file
schema and its error messages (:mod:`goc_framework.model.task_file`), the solvers' affine
test (:func:`is_affine`) and the documentation table (:func:`constraint_table`).

Every argument's value is read by its kind (:meth:`Arg.read
<goc_framework.model.constraints.base.Arg.read>`): names must be strings, numbers finite
and of magnitude at most :data:`~goc_framework.model.constraints.base.MAX_MAGNITUDE`, so
every registered type gets these checks; :func:`register` refuses an unknown kind.
"""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from goc_framework.model.constraints.base import ARG_KINDS, Arg, Constraint

C = TypeVar("C", bound=type[Constraint])

CONSTRAINT_TYPES: dict[str, type[Constraint]] = {}
"""Constraint classes by their task-file ``type``, in registration order (``reach`` is
implicit, not in files, and not registered)."""

_OWN = ("type_name", "summary", "args", "affine")
"""Attributes every registered class must declare itself (not inherit)."""


def register(cls: C) -> C:
    """Class decorator: make a constraint dataclass a task-file ``type``.

    Apply it above ``@dataclass``. The class must declare ``type_name``, ``summary``,
    ``args`` and ``affine`` itself, and every argument must set an ``__init__`` field.

    Args:
        cls: The constraint class.

    Returns:
        ``cls``, now in :data:`CONSTRAINT_TYPES` under ``cls.type_name``.

    Raises:
        TypeError: The class is not a constraint dataclass or its declaration is incomplete
            or inconsistent.
        ValueError: Another class is already registered under the same ``type_name``.
    """
    _check_declaration(cls)
    known = CONSTRAINT_TYPES.get(cls.type_name)
    if known is not None and _key(known) != _key(cls):
        raise ValueError(
            f"constraint type {cls.type_name!r} is already registered by {known.__qualname__}"
        )
    CONSTRAINT_TYPES[cls.type_name] = cls
    return cls


def _key(cls: type) -> tuple[str, str]:
    """``(module, qualname)``: the same class, also across a module reload."""
    return cls.__module__, cls.__qualname__


def _check_declaration(cls: type[Constraint]) -> None:
    """Raise ``TypeError`` unless ``cls`` declares a complete, consistent registration."""
    name = getattr(cls, "__qualname__", repr(cls))
    if not (isinstance(cls, type) and issubclass(cls, Constraint)):
        raise TypeError(f"{name} is not a Constraint subclass")
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{name} is not a dataclass: put @register above @dataclass")
    missing = [a for a in _OWN if a not in vars(cls)]
    if missing:
        raise TypeError(f"{name} does not declare {', '.join(missing)} itself")
    if not cls.type_name or not cls.summary:
        raise TypeError(f"{name} needs a non-empty type_name and summary")
    init_fields = {f.name for f in dataclasses.fields(cls) if f.init}
    names = [a.name for a in cls.args]
    if len(set(names)) != len(names) or "type" in names:
        raise TypeError(f"{name}: argument names must be unique and not 'type'")
    for arg in cls.args:
        if arg.target not in init_fields:
            raise TypeError(f"{name}: argument {arg.name!r} sets no field {arg.target!r}")
        if arg.kind not in ARG_KINDS:
            raise TypeError(
                f"{name}: argument {arg.name!r} has an unknown kind {arg.kind!r}; "
                f"valid: {', '.join(ARG_KINDS)}"
            )


def is_affine(constraint: Constraint | type[Constraint]) -> bool:
    """Whether a constraint's ``phi`` is affine in ``z``, as its own class declares.

    Only the class's own ``affine`` counts (an unregistered subclass of an affine class that
    does not restate it is not affine), so a solver never linearises a changed ``phi``
    once by accident.

    Args:
        constraint: A constraint or constraint class.

    Returns:
        The class's own ``affine`` flag, ``False`` where it declares none.
    """
    cls = constraint if isinstance(constraint, type) else type(constraint)
    return bool(vars(cls).get("affine", False))


def arg_names(cls: type[Constraint]) -> tuple[set[str], set[str]]:
    """``(required, optional)`` argument names of a type's task-file entry (besides ``type``)."""
    required = {a.name for a in cls.args if a.required}
    return required, {a.name for a in cls.args} - required


def takes_kind(cls: type[Constraint], kind: str) -> bool:
    """Whether the type has an argument of ``kind`` (e.g. ``"actor"``)."""
    return any(a.kind == kind for a in cls.args)


def arg_default(cls: type[Constraint], arg: Arg) -> Any:
    """The value the constraint takes when ``arg`` is absent (``None`` if it has none)."""
    field = next(f for f in dataclasses.fields(cls) if f.name == arg.target)  # type: ignore[arg-type]
    if field.default is not dataclasses.MISSING:
        return field.default
    if field.default_factory is not dataclasses.MISSING:
        return field.default_factory()
    return None


def _arg_cell(cls: type[Constraint], arg: Arg) -> str:
    """```name``` plus ``=default`` for an optional scalar argument with a default."""
    default = None if arg.required else arg_default(cls, arg)
    shown = f"={default:g}" if isinstance(default, float) else ""
    return f"`{arg.name}`{shown}"


def _meaning(cls: type[Constraint]) -> str:
    """The table's meaning cell: the summary, marked where the type is edge-only."""
    return f"edge only: {cls.summary}" if cls.edge_only else cls.summary


def constraint_table() -> str:
    """The Markdown table of every registered constraint type, for the docs.

    Returns:
        A ``| type | arguments | meaning |`` table, one row per type in registration
        order; optional scalar arguments show their default (``tol``=0.01). Ends with a
        newline.
    """
    lines = ["| type | arguments | meaning |", "|---|---|---|"]
    for name, cls in CONSTRAINT_TYPES.items():
        args = ", ".join(_arg_cell(cls, a) for a in cls.args)
        lines.append(f"| `{name}` | {args} | {_meaning(cls)} |")
    return "\n".join(lines) + "\n"


__all__ = [
    "CONSTRAINT_TYPES",
    "arg_default",
    "arg_names",
    "constraint_table",
    "is_affine",
    "register",
    "takes_kind",
]
