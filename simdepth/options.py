"""Build command-line options from typed config dataclasses (configuration is typed data)."""

from __future__ import annotations

import argparse
import ast
import inspect
import re
import textwrap
from dataclasses import MISSING, fields, is_dataclass
from pathlib import Path

_TYPES = {"int": int, "float": float, "str": str, "Path": Path}
"""Option types by annotation (``X | None`` takes X's)."""
_ITEMS = re.compile(r"^(?:list|tuple)\[(\w+)(?:, \.\.\.)?\]$")
"""``list[X]`` and ``tuple[X, ...]``: options whose items are X."""


def field_docs(cls) -> dict[str, str]:
    """The one-line docstrings written under each field of a dataclass (and of the dataclasses
    it derives from; its own win)."""
    docs = {}
    for base in reversed([c for c in cls.__mro__ if is_dataclass(c)]):
        docs.update(_own_field_docs(base))
    return docs


def _own_field_docs(cls) -> dict[str, str]:
    """The docstrings under the fields written in ``cls``'s own body."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:] + [None], strict=True):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            if isinstance(nxt, ast.Expr) and isinstance(getattr(nxt, "value", None), ast.Constant):
                docs[node.target.id] = " ".join(str(nxt.value.value).split())
    return docs


def add_dataclass_arguments(
    parser: argparse.ArgumentParser, cls, skip: tuple[str, ...] = ()
) -> None:
    """One ``--field-name`` option per field of ``cls`` (bools as ``--x/--no-x``), its help the
    docstring under the field, required when the field has no default (a ``default_factory``
    gives a fresh default). A ``list[X]`` or ``tuple[X, ...]`` field parses its items as X. A
    field's ``metadata`` may add ``aliases`` (more option names), ``flag`` (the option's name in
    place of ``--field-name``), ``metavar``, ``nargs``, ``action`` (``append``; on a bool
    ``store_true`` or ``store_false``, one flag instead of the pair), ``choices`` (a sequence,
    or a callable that returns one) and ``parse`` (a callable from the option's text; its
    errors, ``ValueError``, are reported by argparse)."""
    # argparse expands "%" in help texts; a docstring's "5 %" must stay literal.
    docs = {k: v.replace("%", "%%") for k, v in field_docs(cls).items()}
    for f in fields(cls):
        if f.name in skip:
            continue
        meta = f.metadata
        names = (meta.get("flag", "--" + f.name.replace("_", "-")), *meta.get("aliases", ()))
        required = f.default is MISSING and f.default_factory is MISSING
        default = f.default
        if default is MISSING:
            default = None if f.default_factory is MISSING else f.default_factory()
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
        kind = _ITEMS.sub(r"\1", kind.removesuffix(" | None"))
        help_text = docs.get(f.name, "")
        if kind == "bool":
            action = meta.get("action", argparse.BooleanOptionalAction)
            parser.add_argument(*names, action=action, default=default, dest=f.name, help=help_text)
            continue
        extra = {k: meta[k] for k in ("metavar", "nargs", "action") if k in meta}
        if "choices" in meta:
            choices = meta["choices"]
            extra["choices"] = list(choices() if callable(choices) else choices)
            if "metavar" in meta:  # the metavar hides the choices: name them in the help
                help_text += f" (one of: {', '.join(map(str, extra['choices']))})"
        parser.add_argument(
            *names,
            type=meta.get("parse", _TYPES.get(kind, str)),
            default=default,
            required=required,
            dest=f.name,
            help=help_text,
            **extra,
        )


def dataclass_from_args(cls, args: argparse.Namespace, **overrides):
    """An instance of ``cls`` from the parsed options (plus ``overrides``)."""
    values = {f.name: getattr(args, f.name) for f in fields(cls) if hasattr(args, f.name)}
    values.update(overrides)
    return cls(**values)


def parse_dataclasses(parser: argparse.ArgumentParser, *classes, argv=None) -> tuple:
    """An instance of each of ``classes`` from ``argv`` (None: the command line), after adding
    each one's options to ``parser`` (:func:`add_dataclass_arguments`)."""
    for cls in classes:
        add_dataclass_arguments(parser, cls)
    args = parser.parse_args(argv)
    return tuple(dataclass_from_args(cls, args) for cls in classes)
