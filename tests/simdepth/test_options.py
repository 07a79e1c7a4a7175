"""simdepth.options: command-line options from a dataclass's fields and docstrings."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field

import pytest

from simdepth.options import field_docs, parse_dataclasses


@dataclass
class Base:
    """Shared fields."""

    seed: int = 1000
    """episode i: seed + i"""


@dataclass
class Options(Base):
    """A command's options."""

    seeds: list[int] = field(default_factory=lambda: [0, 1], metadata={"nargs": "+"})
    """training seeds"""
    variant: list[list[str]] = field(
        default_factory=list, metadata={"nargs": 2, "action": "append"}
    )
    """another row (repeatable)"""
    waypoint: bool = field(default=True, metadata={"flag": "--end-to-end", "action": "store_false"})
    """no waypoint"""
    quick: bool = field(default=False, metadata={"action": "store_true"})
    """tiny budget"""
    progress: bool = True
    """progress bars"""


def parse(argv: list[str]) -> Options:
    (opts,) = parse_dataclasses(argparse.ArgumentParser(), Options, argv=argv)
    return opts


def test_defaults_are_the_fields_defaults_and_factories_give_fresh_ones():
    a, b = parse([]), parse([])
    assert a == Options()
    assert a.seeds == [0, 1] and a.seeds is not b.seeds and a.variant == []


def test_items_flags_and_actions():
    opts = parse(["--seeds", "3", "4", "--variant", "x", "--lr 1", "--variant", "y", "",
                  "--end-to-end", "--quick", "--no-progress", "--seed", "7"])  # fmt: skip
    assert opts.seeds == [3, 4] and opts.variant == [["x", "--lr 1"], ["y", ""]]
    assert (opts.waypoint, opts.quick, opts.progress, opts.seed) == (False, True, False, 7)
    for gone in ("--waypoint", "--no-quick"):  # one flag each, not a pair
        with pytest.raises(SystemExit):
            parse([gone])


def test_help_comes_from_the_docstrings_inherited_ones_too(capsys):
    assert field_docs(Options)["seed"] == "episode i: seed + i"
    with pytest.raises(SystemExit):
        parse(["--help"])
    text = capsys.readouterr().out
    assert "episode i: seed + i" in text and "--end-to-end" in text and "no waypoint" in text
