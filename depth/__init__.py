"""BDEdepth: networks, augmentations, losses, training and evaluation of self-supervised depth."""

from typing import Any

# Exported lazily so that ``import depth.geometry`` (used by the dataset generator) does not
# import the networks.
_LAZY = {"DepthEstimator": "depth.estimator", "FastPath": "depth.estimator"}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'depth' has no attribute {name!r}")
