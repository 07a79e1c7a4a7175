"""The error of a wrapper that needs the exact depth (``info["depth_true"]``) and lacks it."""

from simdepth.errors import SimdepthError


class DepthTruthMissing(SimdepthError, RuntimeError):
    """A wrapper needs the exact depth and the environment does not report it."""


def need_truth(where: str) -> DepthTruthMissing:
    return DepthTruthMissing(
        f"{where} has no 'depth_true': scale='median-true' and depth_error=True need the exact "
        "depth; make the environment with info_depth_true=True"
    )
