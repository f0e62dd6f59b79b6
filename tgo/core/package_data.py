"""The package's own files and version.

Example::

    from tgo.core.package_data import data_path
    demos = data_path("planar_demos.npz")   # a file shipped in tgo/data
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__version__ = "0.1.0"


def data_path(name: str) -> Path:
    """Path of a data file shipped in ``tgo/data`` (e.g. ``"planar_demos.npz"``)."""
    return Path(str(resources.files("tgo") / "data" / name))
