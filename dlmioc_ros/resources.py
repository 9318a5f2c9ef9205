"""Where the package's data is, in a source tree and after an install (ROS-free).

The sample bags and the robot files are installed twice over (``setup.py``): as data files under
``<prefix>/share/dlmioc_ros/`` (what ``colcon build`` and a wheel both install; ament_index finds
the colcon share directory) and the robot files also as package data beside the code
(``importlib.resources``).  ``share_path`` looks, in order, in the source tree (an editable
install or a checkout), the ament_index share directory of the package, and ``sys.prefix/share``.
``package://<pkg>/<path>`` URIs (the ROS convention for robot descriptions) resolve with
``resolve_uri``: this package's through ``share_path``, others' through ament_index.
"""

from __future__ import annotations

import os
import sys
from importlib import resources
from pathlib import Path

from dlmioc_ros.errors import DlmiocError

__all__ = ["PACKAGE", "ResourceError", "resolve_uri", "sample_bags_path", "share_path"]

PACKAGE = "dlmioc_ros"


class ResourceError(DlmiocError, ValueError):
    """Package data or a ``package://`` resource cannot be found."""


def _source_root() -> Path:
    return Path(__file__).resolve().parent.parent


def _ament_share(package: str) -> Path | None:
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, LookupError, OSError):  # OSError: no AMENT_PREFIX_PATH
        return None


def _candidates(relative: str) -> list[Path]:
    found = [_source_root() / relative]
    if relative.startswith("robots/"):  # package data beside the code
        found.append(Path(str(resources.files(PACKAGE))) / relative)
    share = _ament_share(PACKAGE)
    if share is not None:
        found.append(share / relative)
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix, os.environ.get("VIRTUAL_ENV", ""))):
        if prefix:
            found.append(Path(prefix) / "share" / PACKAGE / relative)
    return found


def share_path(relative: str) -> Path:
    """The installed (or source-tree) path of ``relative`` (e.g. ``bags/sample``, ``robots/x.yaml``)."""
    candidates = _candidates(relative.strip("/"))
    for path in candidates:
        if path.exists():
            return path
    looked = ", ".join(str(p) for p in candidates)
    raise ResourceError(f"no {relative!r} in the dlmioc_ros data (looked in {looked})")


def sample_bags_path() -> Path:
    """The bundled sample demonstrations (``bags/sample``)."""
    return share_path("bags/sample")


def resolve_uri(uri: str) -> Path:
    """A file path for ``uri``: ``package://<pkg>/<path>``, ``file://<path>`` or a plain path."""
    if uri.startswith("file://"):
        return Path(uri[len("file://") :])
    if not uri.startswith("package://"):
        return Path(uri)
    package, _, relative = uri[len("package://") :].partition("/")
    if not package or not relative:
        raise ResourceError(f"{uri!r} is not package://<package>/<path>")
    if package == PACKAGE:
        return share_path(relative)
    share = _ament_share(package)
    if share is None:
        raise ResourceError(f"{uri!r}: package {package!r} is not in the ament index (AMENT_PREFIX_PATH)")
    return share / relative
