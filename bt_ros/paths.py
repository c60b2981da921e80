"""Where tree files are: plain paths, and ``package://PKG/path`` as ROS users write them.

A ``package://`` URL is looked up in the ament index (a colcon install or an apt ROS
install, found through AMENT_PREFIX_PATH), then in this Python environment's own
``share/`` folder (a pip install, where nothing sets AMENT_PREFIX_PATH), then, for
bt_ros itself, in the source checkout it runs from (an editable install).
"""
from __future__ import annotations

import os
import sys

PREFIX = "package://"


class PackagePathError(ValueError):
    """A ``package://`` URL that names no installed package or file."""


def _share_dirs(package: str) -> list[str]:
    found: list[str] = []
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        pass
    else:
        try:
            found.append(get_package_share_directory(package))
        except (PackageNotFoundError, ValueError, LookupError, OSError):  # OSError: no AMENT_PREFIX_PATH
            pass
    for prefix in dict.fromkeys([sys.prefix, sys.base_prefix]):
        candidate = os.path.join(prefix, "share", package)
        if os.path.isdir(candidate):
            found.append(candidate)
    if package == "bt_ros":
        checkout = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        if os.path.isfile(os.path.join(checkout, "package.xml")):
            found.append(checkout)
    return list(dict.fromkeys(found))


def _inside(path: str, directory: str) -> bool:
    try:
        return os.path.commonpath([path, directory]) == directory
    except ValueError:
        return False


def package_share_dirs(package: str = "bt_ros") -> tuple[str, ...]:
    """The share directories a ``package://PACKAGE/`` URL is looked up in (realpath'd),
    e.g. as the default directories the executor may read trees from."""
    return tuple(dict.fromkeys(os.path.realpath(d) for d in _share_dirs(package)))


def resolve_package_url(url: str) -> str:
    """``package://bt_ros/trees/demo.yaml`` -> an existing file path, or PackagePathError."""
    rest = url[len(PREFIX):]
    package, _, relative = rest.partition("/")
    if not package or not relative:
        raise PackagePathError(f"{url!r}: expected package://PACKAGE/path/to/file")
    shares = _share_dirs(package)
    if not shares:
        raise PackagePathError(f"{url!r}: no installed ROS package {package!r} (looked in the ament index and {sys.prefix}/share)")
    for share in shares:
        candidate = os.path.join(share, relative)
        if not _inside(os.path.realpath(candidate), os.path.realpath(share)):
            raise PackagePathError(f"{url!r}: the path leaves the package's share directory")
        if os.path.exists(candidate):
            return candidate
    raise PackagePathError(f"{url!r}: package {package!r} has no file {relative!r} (looked in {', '.join(shares)})")


def resolve(path: str, base_dir: str) -> str:
    """The loader's resolver: package URLs, else paths relative to the naming file.

    Raises :class:`PackagePathError` for a package URL that names no file (or leaves
    its package); the loader reports it where the URL is written.
    """
    if path.startswith(PREFIX):
        return resolve_package_url(path)
    return path if os.path.isabs(path) else os.path.normpath(os.path.join(base_dir, path))
