"""Reading weight files safely, renaming state-dict keys, and strict loading with clear errors.

Shared by ImageNet initialisation (``--pretrained PATH``) and by ``depth.checkpoint``.
"""

from __future__ import annotations

import logging
import os
import pickle
import re
import zipfile
from collections.abc import Iterable, Mapping
from pathlib import Path

import torch
from torch import nn

from simdepth.errors import SimdepthError

log = logging.getLogger(__name__)

# How many offending keys an error message lists before it says "... and N more".
_MAX_LISTED = 12


class CheckpointError(SimdepthError, ValueError):
    """A weights file is missing, unreadable, unsafe, or does not fit the network."""


def read_weights_file(path: str | os.PathLike[str], map_location: str | torch.device = "cpu"):
    """``torch.load`` a file without running code from it (``weights_only=True``).

    Raises ``CheckpointError`` for a missing file, a corrupt or truncated one, and one that
    holds anything but tensors, numbers, strings and plain containers."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"weights file not found: {p}")
    try:
        return torch.load(p, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        found = re.search(r"GLOBAL (\S+)", str(err))
        if found:
            raise CheckpointError(
                f"{p} holds objects other than tensors, numbers, strings and plain containers "
                f"({found.group(1)}); refusing to load it, since that would run code from the file"
            ) from None
        raise CheckpointError(f"{p} is not a readable PyTorch file (corrupt?)") from None
    except (RuntimeError, EOFError, zipfile.BadZipFile, OSError, ValueError) as err:
        raise CheckpointError(
            f"{p} is not a readable PyTorch file (corrupt or truncated?): {err}"
        ) from None


def unwrap_state_dict(obj: object, source: str = "weights file") -> dict[str, torch.Tensor]:
    """The tensor dict inside what common training scripts save: a bare state dict, or one
    under ``"state_dict"`` / ``"model"``; a ``module.`` prefix (DataParallel) is removed."""
    if isinstance(obj, Mapping):
        for key in ("state_dict", "model"):
            if isinstance(obj.get(key), Mapping):
                obj = obj[key]
                break
    if not isinstance(obj, Mapping) or not all(isinstance(v, torch.Tensor) for v in obj.values()):
        raise CheckpointError(f"{source} does not hold a state dict (a dict of tensors)")
    return {(k[7:] if k.startswith("module.") else k): v for k, v in obj.items()}


def rename_keys(state: Mapping[str, torch.Tensor], prefixes: Mapping[str, str]) -> dict:
    """Rename keys by module prefix: the longest prefix of ``prefixes`` that matches whole
    dotted components of a key is replaced by its value. Keys matching none are kept."""
    ordered = sorted(prefixes.items(), key=lambda kv: -len(kv[0]))
    out: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        new = key
        for old_prefix, new_prefix in ordered:
            if key == old_prefix or key.startswith(old_prefix + "."):
                new = new_prefix + key[len(old_prefix) :]
                break
        out[new] = value
    return out


def _listing(keys: Iterable[str]) -> str:
    keys = sorted(keys)
    shown = ", ".join(keys[:_MAX_LISTED])
    more = len(keys) - _MAX_LISTED
    return shown + (f", ... and {more} more" if more > 0 else "")


def check_state(
    expected: Mapping[str, torch.Tensor],
    state: Mapping[str, torch.Tensor],
    what: str,
    ignore_prefixes: tuple[str, ...] = (),
) -> list[str]:
    """Check that ``state`` has every key of ``expected`` with its shape, and nothing else
    except keys under ``ignore_prefixes`` (returned, sorted). Missing ``num_batches_tracked``
    counters are tolerated: older files lack them and they are unused with a fixed momentum.

    Raises ``CheckpointError`` naming the missing, unexpected and wrongly shaped keys."""
    ignored = sorted(k for k in state if k not in expected and k.startswith(ignore_prefixes))
    unexpected = [k for k in state if k not in expected and not k.startswith(ignore_prefixes)]
    missing = [k for k in expected if k not in state and not k.endswith("num_batches_tracked")]
    wrong = [
        f"{k} (file {tuple(state[k].shape)}, network {tuple(v.shape)})"
        for k, v in expected.items()
        if k in state and tuple(state[k].shape) != tuple(v.shape)
    ]
    if missing or unexpected or wrong:
        parts = [f"the {what} weights do not fit the network"]
        if missing:
            parts.append(f"missing {len(missing)}: {_listing(missing)}")
        if unexpected:
            parts.append(f"unexpected {len(unexpected)}: {_listing(unexpected)}")
        if wrong:
            parts.append(f"wrong shape {len(wrong)}: {_listing(wrong)}")
        raise CheckpointError("; ".join(parts))
    if ignored:
        log.info("%s: ignored %d unused keys: %s", what, len(ignored), _listing(ignored))
    return ignored


def load_state_strict(
    module: nn.Module,
    state: Mapping[str, torch.Tensor],
    what: str,
    ignore_prefixes: tuple[str, ...] = (),
) -> list[str]:
    """Load ``state`` into ``module`` after ``check_state`` against the module's own state
    dict; returns the ignored keys (e.g. an ImageNet classifier, which no depth network uses)."""
    own = module.state_dict()
    ignored = check_state(own, state, what, ignore_prefixes)
    module.load_state_dict({k: state.get(k, v) for k, v in own.items()}, strict=True)
    return ignored
