"""Locates the Franka Panda description shipped with example-robot-data (no downloads)."""

from __future__ import annotations

import importlib.metadata
import os
import sysconfig
from pathlib import Path

_RELATIVE_ROBOTS_DIR = Path("cmeel.prefix", "share", "example-robot-data", "robots")
ENV_OVERRIDE = "GPS_EXAMPLE_ROBOT_DATA_ROBOTS"


def robots_dir() -> Path:
    """The ``robots/`` folder of example-robot-data.

    Looks at ``$GPS_EXAMPLE_ROBOT_DATA_ROBOTS`` first, then the installed
    ``example-robot-data`` distribution, then site-packages.

    Raises:
        FileNotFoundError: naming the places searched.
    """
    candidates: list[Path] = []
    if os.environ.get(ENV_OVERRIDE):
        candidates.append(Path(os.environ[ENV_OVERRIDE]))
    try:
        candidates.append(Path(importlib.metadata.distribution("example-robot-data").locate_file(_RELATIVE_ROBOTS_DIR)))
    except importlib.metadata.PackageNotFoundError:
        pass
    for key in ("purelib", "platlib"):
        candidates.append(Path(sysconfig.get_paths()[key]) / _RELATIVE_ROBOTS_DIR)
    for path in candidates:
        if (path / "panda_description" / "urdf" / "panda.urdf").is_file():
            return path
    raise FileNotFoundError(
        "example-robot-data's panda_description was not found; install the 'example-robot-data' "
        f"package or set ${ENV_OVERRIDE}. Searched: {[str(p) for p in candidates]}"
    )


def panda_urdf_path() -> Path:
    """Absolute path of ``panda_description/urdf/panda.urdf``."""
    return robots_dir() / "panda_description" / "urdf" / "panda.urdf"


def package_dirs() -> list[str]:
    """``package_dirs`` for pinocchio: the folder that contains ``example-robot-data/``'s robots."""
    # The URDF's mesh URIs read package://example-robot-data/robots/..., so the
    # package root is the folder *above* example-robot-data.
    return [str(robots_dir().parent.parent)]
