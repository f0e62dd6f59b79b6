"""Fitted body spheres kept on disk, so that the same robot is fitted once, not on every run.

An entry is one JSON file named by a SHA-256 key of everything the fit depends on: the URDF
text, the content of every collision mesh it references, the fit's settings, the links and
cover options asked for, and the source of the fitting code itself (a changed fit algorithm
never reads an old entry). The folder is ``$TGO_CACHE_DIR/spheres``, else
``$XDG_CACHE_HOME/tgo/spheres``, else ``~/.cache/tgo/spheres``. An entry that cannot be read
back (a truncated or edited file) is refitted and rewritten, with a warning; it is never used.

Example::

    from tgo.robot.spheres.fit_cache import cache_folder, clear_cache, entries
    cache_folder()          # PosixPath('/home/me/.cache/tgo/spheres')
    entries()               # [(path, bytes), ...]
    clear_cache()           # the number of entries removed
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import Callable

import numpy as np

from tgo.robot.packages import resolve_mesh
from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.spheres.fit_result import LinkFit, SphereFit, SphereFitConfig
from tgo.robot.urdf import collision_shapes

__all__ = ["CACHE_FORMAT", "cache_folder", "cache_key", "cached_fit", "clear_cache", "entries"]

CACHE_FORMAT = 1
_CODE = ("fit.py", "k_spheres.py", "link_geometry.py", "primitive_covers.py", "body_spheres.py")


def cache_folder(folder: str | Path | None = None) -> Path:
    """``folder``, or the user's cache folder for fitted spheres (see the module docstring)."""
    if folder is not None:
        return Path(folder)
    if os.environ.get("TGO_CACHE_DIR"):
        return Path(os.environ["TGO_CACHE_DIR"]) / "spheres"
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "tgo" / "spheres"


def _mesh_digests(urdf: str | bytes, base_dir, package_dirs) -> list[str] | None:
    """SHA-256 of every collision mesh file, in the URDF's order; None if one cannot be found
    (the fit itself then says which)."""
    out = []
    for shape in collision_shapes(urdf):
        if shape.kind != "mesh":
            continue
        try:
            path = resolve_mesh(shape.params["filename"], base_dir, package_dirs)
        except ValueError:
            return None
        out.append(f"{shape.params['filename']}:{hashlib.sha256(path.read_bytes()).hexdigest()}")
    return out


def cache_key(urdf: str | bytes, base_dir, package_dirs, config: SphereFitConfig, links, cover_options) -> str | None:
    """The entry's key, or None where a mesh cannot be found."""
    meshes = _mesh_digests(urdf, base_dir, package_dirs)
    if meshes is None:
        return None
    here = Path(__file__).parent
    code = [hashlib.sha256((here / name).read_bytes()).hexdigest() for name in _CODE]
    raw = urdf.encode("utf-8") if isinstance(urdf, str) else bytes(urdf)
    text = json.dumps({"format": CACHE_FORMAT, "urdf": hashlib.sha256(raw).hexdigest(), "meshes": meshes, "config": dataclasses.asdict(config),
                       "links": None if links is None else list(links), "cover": sorted(map(list, cover_options.items())),
                       "code": code}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _to_json(fit: SphereFit, key: str) -> dict:
    others = fit.others
    return {"format": CACHE_FORMAT, "key": key, "config": dataclasses.asdict(fit.config),
            "links": [{f.name: (getattr(lf, f.name).tolist() if isinstance(getattr(lf, f.name), np.ndarray)
                                else getattr(lf, f.name)) for f in dataclasses.fields(lf)} for lf in fit.links],
            "others": None if others is None else {"links": list(others.links), "offsets": others.offsets.tolist(),
                                                    "radii": others.radii.tolist()}}


def _from_json(data: dict, key: str, config: SphereFitConfig) -> SphereFit:
    if data.get("format") != CACHE_FORMAT or data.get("key") != key or data.get("config") != dataclasses.asdict(config):
        raise ValueError("the entry's format, key or settings differ from its name")
    links = []
    for entry in data["links"]:
        centres, radii = np.asarray(entry["centres"], dtype=np.float64).reshape(-1, 3), np.asarray(entry["radii"], dtype=np.float64)
        if centres.shape[0] != radii.shape[0] or not (np.isfinite(centres).all() and np.isfinite(radii).all()):
            raise ValueError(f"link '{entry['link']}': centres and radii do not match or are not finite")
        links.append(LinkFit(str(entry["link"]), centres, radii, *(float(entry[k]) for k in (
            "hull_volume", "union_volume", "union_volume_error", "coverage", "overshoot"))))
    o = data["others"]
    others = None if o is None else BodySpheres(tuple(o["links"]), np.asarray(o["offsets"], dtype=np.float64).reshape(-1, 3),
                                                np.asarray(o["radii"], dtype=np.float64))
    return SphereFit(tuple(links), others, config)


def cached_fit(folder: Path, key: str, config: SphereFitConfig, compute: Callable[[], SphereFit]) -> SphereFit:
    """The fit of entry ``key`` in ``folder``: read back, or computed by ``compute()`` and written
    (atomically). A file that cannot be read back is refitted and rewritten, with a warning."""
    path = folder / f"{key}.json"
    if path.is_file():
        try:
            return _from_json(json.loads(path.read_text()), key, config)
        except (ValueError, KeyError, TypeError, AttributeError, OSError) as exc:
            warnings.warn(f"body spheres: the cached fit {path} cannot be read ({type(exc).__name__}: {exc}); "
                          "fitting again and replacing it", RuntimeWarning, stacklevel=3)
    fit = compute()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(json.dumps(_to_json(fit, key)))
        tmp.replace(path)
    except OSError as exc:  # a read-only or full cache folder costs the next run a fit, nothing more
        warnings.warn(f"body spheres: cannot write the fit cache {path} ({exc})", RuntimeWarning, stacklevel=3)
    return fit


def entries(folder: str | Path | None = None) -> list[tuple[Path, int]]:
    """The cached fits: (file, bytes), oldest first."""
    root = cache_folder(folder)
    files = sorted(root.glob("*.json"), key=lambda p: p.stat().st_mtime) if root.is_dir() else []
    return [(p, p.stat().st_size) for p in files]


def clear_cache(folder: str | Path | None = None) -> int:
    """Remove every cached fit; returns how many were removed."""
    removed = 0
    for path, _ in entries(folder):
        path.unlink(missing_ok=True)
        removed += 1
    return removed
