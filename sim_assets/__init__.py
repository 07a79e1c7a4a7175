"""MJCF assets shipped with simdepth (the robot and its camera rig)."""

from pathlib import Path

ASSET_DIR = Path(__file__).resolve().parent


def asset_path(name: str) -> Path:
    """Absolute path of a shipped asset, e.g. ``asset_path("robot.xml")``."""
    path = ASSET_DIR / name
    if not path.exists():
        raise FileNotFoundError(f"simdepth asset {name!r} not found in {ASSET_DIR}")
    return path
