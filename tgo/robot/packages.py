"""Where robot files live: ROS package folders, mesh paths and the example-robot-data package.

A URDF names its meshes by paths relative to itself, ``file://`` paths or ``package://name/...``
paths; :func:`resolve_mesh` finds the file, looking for package folders with
:func:`package_roots`. :func:`find_example_robot_data` finds the robots of the
``example-robot-data`` package (the Franka Panda, the UR5, ...) offline.

Example::

    from tgo.robot.packages import find_example_robot_data, package_roots, resolve_mesh
    share = find_example_robot_data()                  # .../share/example-robot-data
    urdf = share / "robots/ur_description/urdf/ur5_robot.urdf"
    package_roots("example-robot-data")                # folders that may hold that package
    resolve_mesh("package://example-robot-data/robots/ur_description/meshes/ur5/collision/base.stl",
                 urdf.parent, None)
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Mapping

__all__ = ["package_roots", "resolve_mesh", "find_example_robot_data"]


def package_roots(package: str, base_dir=None, package_dirs=None) -> list[Path]:
    """Folders that may hold ROS package ``package`` (for ``package://package/...`` paths), in
    order: ``package_dirs`` (a mapping ``{name: folder}`` or folders that are packages or hold
    them, as ``--package-path`` gives), ``$ROS_PACKAGE_PATH``, ``share/`` of every prefix in
    ``$AMENT_PREFIX_PATH`` and ``$CMAKE_PREFIX_PATH``, the share folders of the example-robot-data
    package, and the folders above ``base_dir`` (the URDF's) named ``package``."""
    dirs: list[Path] = []
    if isinstance(package_dirs, Mapping):
        if package in package_dirs:
            dirs.append(Path(package_dirs[package]))
        search = []
    else:
        search = [Path(d) for d in package_dirs or ()]
    search += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    for var in ("AMENT_PREFIX_PATH", "CMAKE_PREFIX_PATH"):
        search += [Path(d) / "share" for d in os.environ.get(var, "").split(os.pathsep) if d]
    try:
        erd = find_example_robot_data()
        search += [erd.parent, erd, erd / "robots"]  # share/, share/example-robot-data, its robots/
    except ValueError:
        pass
    for d in search:
        dirs += [d] if d.name == package else [d / package]
    if base_dir is not None:  # a package folder above the URDF
        dirs += [p for p in [Path(base_dir), *Path(base_dir).parents] if p.name == package]
    return list(dict.fromkeys(dirs))


def resolve_mesh(filename: str, base_dir, package_dirs) -> Path:
    """The file of a URDF mesh path: ``package://name/...`` in a folder of :func:`package_roots`,
    ``file://`` and plain paths relative to ``base_dir`` (the URDF's folder)."""
    if filename.startswith("package://"):
        rest = filename[len("package://") :].lstrip("/")  # package:///name/... (an empty host) is package://name/...
        pkg, _, rest = rest.partition("/")
        roots = package_roots(pkg, base_dir, package_dirs)
        for root in roots:
            if (root / rest).is_file():
                return root / rest
        raise ValueError(f"robot: mesh '{filename}' not found: no folder of package '{pkg}' holds {rest}; pass "
                         f"--package-path DIR (package_dirs=[DIR]) with DIR the folder '{pkg}' or a folder that holds it")
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    path = Path(filename)
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    if not path.is_file():
        raise ValueError(f"robot: mesh file not found: {path}")
    return path


def find_example_robot_data() -> Path:
    """The ``share/example-robot-data`` folder of the ``example-robot-data`` package (its
    ``robots/`` holds the URDFs). Looked up, in order, in ``$TGO_EXAMPLE_ROBOT_DATA``, the
    installed distribution's file list, and ``cmeel.prefix/share/example-robot-data`` under every
    site-packages folder; raises ValueError with the install command if none is found."""
    tried = []
    env = os.environ.get("TGO_EXAMPLE_ROBOT_DATA")
    candidates: list[Path] = [Path(env)] if env else []
    try:
        from importlib import metadata

        dist = metadata.distribution("example-robot-data")
        for f in dist.files or ():
            parts = Path(str(f)).parts
            if "example-robot-data" in parts and "robots" in parts:
                i = parts.index("example-robot-data")
                candidates.append(Path(dist.locate_file(Path(*parts[: i + 1]))))
                break
    except Exception:  # not installed, or no RECORD
        pass
    import site
    import sysconfig

    dirs = [sysconfig.get_paths().get(k) for k in ("purelib", "platlib")] + list(sys.path)
    try:
        dirs += site.getsitepackages() + [site.getusersitepackages()]
    except Exception:
        pass
    for d in dirs:
        if d:
            candidates.append(Path(d) / "cmeel.prefix" / "share" / "example-robot-data")
    for c in candidates:
        tried.append(str(c))
        if (c / "robots").is_dir():
            return c
    raise ValueError(
        "robot 'panda': the example-robot-data package was not found (looked in "
        f"{', '.join(dict.fromkeys(tried)) or 'nothing'}); install it with `pip install example-robot-data` "
        "or set TGO_EXAMPLE_ROBOT_DATA to the folder that holds its robots/"
    )
