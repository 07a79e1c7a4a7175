"""Build command-line options from typed config dataclasses (configuration is typed data)."""

from __future__ import annotations

import argparse
import ast
import inspect
import textwrap
from dataclasses import MISSING, fields

_TYPES = {"int": int, "float": float, "str": str, "int | None": int, "float | None": float}


def field_docs(cls) -> dict[str, str]:
    """The one-line docstrings written under each field of a dataclass."""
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
    """One ``--field-name`` option per field of ``cls`` (bools as ``--x/--no-x``), plus the
    other names in the field's ``metadata["aliases"]``."""
    # argparse expands "%" in help texts; a docstring's "5 %" must stay literal.
    docs = {k: v.replace("%", "%%") for k, v in field_docs(cls).items()}
    for f in fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        aliases = tuple(f.metadata.get("aliases", ()))
        default = f.default if f.default is not MISSING else None
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "str")
        if kind in ("bool", "bool | None"):
            parser.add_argument(
                flag,
                *aliases,
                action=argparse.BooleanOptionalAction,
                default=default,
                help=docs.get(f.name, ""),
            )
        else:
            parser.add_argument(
                flag,
                *aliases,
                type=_TYPES.get(kind, str),
                default=default,
                help=docs.get(f.name, ""),
            )


def dataclass_from_args(cls, args: argparse.Namespace, **overrides):
    """An instance of ``cls`` from the parsed options (plus ``overrides``)."""
    values = {f.name: getattr(args, f.name) for f in fields(cls) if hasattr(args, f.name)}
    values.update(overrides)
    return cls(**values)
