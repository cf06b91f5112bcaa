"""Where the robot's files live: the composed URDF in `robots/`, meshes in `example-robot-data`.

Mesh paths in the URDF are `package://example-robot-data/robots/...` URIs. They resolve against
the `share/` folder of the installed `example-robot-data` wheel (cmeel layout), so the same URDF
works on every machine where the package is installed; nothing is downloaded.
"""

from __future__ import annotations

import functools
import importlib.metadata
from pathlib import Path

PACKAGE_URI = "package://"
ERD_PACKAGE = "example-robot-data"

#: Repository folder holding the composed robot description and its generator.
ROBOTS_DIR = Path(__file__).resolve().parents[2] / "robots"
ROBOT_DIR = ROBOTS_DIR / "franka_allegro"
URDF_PATH = ROBOT_DIR / "franka_allegro.urdf"
SPHERES_PATH = ROBOT_DIR / "collision_spheres.json"


@functools.cache
def erd_share_dir() -> Path:
    """The `share/` folder that contains `example-robot-data/robots/...` (a Pinocchio package dir)."""
    try:
        dist = importlib.metadata.distribution(ERD_PACKAGE)
    except importlib.metadata.PackageNotFoundError as err:
        raise FileNotFoundError(
            "The 'example-robot-data' package is not installed; install it with `pip install example-robot-data`."
        ) from err
    for f in dist.files or ():
        parts = Path(f).parts
        if ERD_PACKAGE in parts and "robots" in parts:
            i = parts.index(ERD_PACKAGE)
            share = Path(dist.locate_file(Path(*parts[:i]))).resolve()
            if (share / ERD_PACKAGE / "robots").is_dir():
                return share
    raise FileNotFoundError(f"'{ERD_PACKAGE}' is installed but its robots/ folder was not found")


def erd_robot_file(relative: str) -> Path:
    """Absolute path of a file under `example-robot-data/robots/`, e.g. 'panda_description/urdf/panda.urdf'."""
    path = erd_share_dir() / ERD_PACKAGE / "robots" / relative
    if not path.exists():
        raise FileNotFoundError(f"example-robot-data has no file robots/{relative}")
    return path


def resolve_uri(uri: str) -> str:
    """Turn a `package://example-robot-data/...` URI (or a plain path) into an absolute file path."""
    if uri.startswith(PACKAGE_URI):
        return str(erd_share_dir() / uri[len(PACKAGE_URI) :])
    return uri


def yourdfpy_filename_handler(fname: str) -> str:
    """Filename handler for `yourdfpy.URDF.load` resolving package URIs."""
    return resolve_uri(fname)
