"""Build command-line options from typed config dataclasses (configuration is typed data)."""

from __future__ import annotations

import argparse
import ast
import inspect
import textwrap
from dataclasses import MISSING, fields
from pathlib import Path

_TYPES = {"int": int, "float": float, "str": str, "Path": Path}
"""Option types by annotation (``X | None`` takes X's)."""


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
    """One ``--field-name`` option per field of ``cls`` (bools as ``--x/--no-x``), its help the
    docstring under the field, required when the field has no default. A field's
    ``metadata`` may add ``aliases`` (more option names), ``metavar``, ``nargs``, ``choices`` (a sequence,
    or a callable that returns one) and ``parse`` (a callable from the option's text; its
    errors, ``ValueError``, are reported by argparse)."""
    # argparse expands "%" in help texts; a docstring's "5 %" must stay literal.
    docs = {k: v.replace("%", "%%") for k, v in field_docs(cls).items()}
    for f in fields(cls):
        if f.name in skip:
            continue
        flag = "--" + f.name.replace("_", "-")
        meta = f.metadata
        aliases = tuple(meta.get("aliases", ()))
        required = f.default is MISSING and f.default_factory is MISSING
        default = None if f.default is MISSING else f.default
        kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "str")
        kind = kind.removesuffix(" | None")
        extra = {k: meta[k] for k in ("metavar", "nargs") if k in meta}
        help_text = docs.get(f.name, "")
        if "choices" in meta:
            choices = meta["choices"]
            extra["choices"] = list(choices() if callable(choices) else choices)
            if "metavar" in meta:  # the metavar hides the choices: name them in the help
                help_text += f" (one of: {', '.join(map(str, extra['choices']))})"
        if kind == "bool":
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
                type=meta.get("parse", _TYPES.get(kind, str)),
                default=default,
                required=required,
                help=help_text,
                **extra,
            )


def dataclass_from_args(cls, args: argparse.Namespace, **overrides):
    """An instance of ``cls`` from the parsed options (plus ``overrides``)."""
    values = {f.name: getattr(args, f.name) for f in fields(cls) if hasattr(args, f.name)}
    values.update(overrides)
    return cls(**values)
