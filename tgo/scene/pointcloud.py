"""Point clouds: reading and writing PLY, PCD and XYZ files, and sphere sets by the voxel method.

The paper captured its obstacles with a Kinect and represented them as sets of spheres
(Sec. IV-B). :func:`voxel_spheres` does that for any point cloud: the points are binned into
cubic voxels of side ``resolution``; every occupied voxel gets one sphere at the centroid of its
points, with radius ``radius`` (default: the voxel's half-diagonal, so neighbouring spheres
overlap into a closed shell), raised where needed so that every point of the voxel lies inside
it. Every input point is therefore covered.

Example::

    import numpy as np
    import tgo
    from tgo.scene.pointcloud import load_point_cloud, save_point_cloud, voxel_spheres
    pts = np.random.rand(1000, 3) * 0.1
    save_point_cloud("box.ply", pts)
    centers, radii = voxel_spheres(load_point_cloud("box.ply"), resolution=0.02)
    scene = tgo.Scene.from_points(pts, resolution=0.02)           # the same as a Scene
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

__all__ = ["load_point_cloud", "save_point_cloud", "voxel_spheres", "POINT_CLOUD_SUFFIXES"]

POINT_CLOUD_SUFFIXES = (".ply", ".pcd", ".xyz", ".txt", ".csv")


def _check_points(points, what: str = "point cloud") -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise ValueError(f"{what}: expected points of shape (K, 2) or (K, 3), got {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError(f"{what}: expected finite coordinates, got NaN or inf")
    return pts


def load_point_cloud(path: str | Path) -> np.ndarray:
    """Points (K, 3) float64 from a ``.ply`` (trimesh: point cloud or mesh vertices), ``.pcd``
    (ASCII or binary, fields x y z) or ``.xyz``/``.txt``/``.csv`` (numpy: the first three
    columns, whitespace or comma separated) file. NaN points (PCD's invalid returns) are dropped."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"point cloud: file not found: {path}")
    suffix = path.suffix.lower()
    if suffix == ".ply":
        import trimesh

        geom = trimesh.load(str(path), process=False)
        if isinstance(geom, trimesh.Scene):
            geom = trimesh.util.concatenate(list(geom.geometry.values()))
        pts = np.asarray(geom.vertices, dtype=np.float64)
    elif suffix == ".pcd":
        pts = _read_pcd(path)
    elif suffix in (".xyz", ".txt", ".csv"):
        text = path.read_text()
        rows = [l for l in text.splitlines() if l.strip() and not l.lstrip().startswith("#")]
        if not rows:
            return np.zeros((0, 3))
        delim = "," if "," in rows[0] else None
        pts = np.loadtxt(path, delimiter=delim, ndmin=2, comments="#")
        if pts.shape[1] < 3:
            raise ValueError(f"point cloud: {path}: expected 3-D points (x y z per row), got {pts.shape[1]} columns")
        pts = pts[:, :3]
    else:
        raise ValueError(f"point cloud: unsupported file type '{suffix}' ({path}), expected one of {POINT_CLOUD_SUFFIXES}")
    pts = pts[np.isfinite(pts).all(1)]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"point cloud: {path}: expected 3-D points, got shape {pts.shape}")
    return pts


def _read_pcd(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    fields = header.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(fields):
        raise ValueError(f"point cloud: {path}: expected PCD fields x y z, got {fields}")
    sizes = [int(v) for v in header.get("SIZE", ["4"] * len(fields))]
    types = header.get("TYPE", ["F"] * len(fields))
    counts = [int(v) for v in header.get("COUNT", ["1"] * len(fields))]
    n = int(header.get("POINTS", header.get("WIDTH", ["0"]))[0])
    data = header["DATA"][0].lower()
    cols = []
    for f, c in zip(fields, counts):
        cols += [f] * c
    if data == "ascii":
        arr = np.loadtxt(raw[pos:].decode("ascii").splitlines(), ndmin=2)
        arr = arr.reshape(-1, len(cols))
    elif data == "binary":
        kinds = {"F": "f", "I": "i", "U": "u"}
        per_col = [f"<{kinds[t.upper()]}{s}" for s, t, c in zip(sizes, types, counts) for _ in range(c)]
        dtype = np.dtype([(f"c{i}", dt) for i, dt in enumerate(per_col)])
        rec = np.frombuffer(raw[pos : pos + n * dtype.itemsize], dtype=dtype, count=n)
        arr = np.stack([rec[f"c{i}"].astype(np.float64) for i in range(len(cols))], 1)
    else:
        raise ValueError(f"point cloud: {path}: unsupported PCD DATA '{data}' (expected ascii or binary)")
    return np.stack([arr[:, cols.index(k)] for k in "xyz"], 1).astype(np.float64)


def save_point_cloud(path: str | Path, points, colors=None) -> Path:
    """Write points (K, 3) as ``.ply`` (binary, via trimesh; optional uint8 colors (K, 3|4)),
    ``.pcd`` (ASCII) or ``.xyz``/``.txt`` (text)."""
    path = Path(path)
    pts = _check_points(points)
    if pts.shape[1] == 2:
        pts = np.concatenate([pts, np.zeros((len(pts), 1))], 1)
    path.parent.mkdir(parents=True, exist_ok=True)
    suffix = path.suffix.lower()
    if suffix == ".ply":
        import trimesh

        cloud = trimesh.PointCloud(pts, colors=None if colors is None else np.asarray(colors, dtype=np.uint8))
        path.write_bytes(cloud.export(file_type="ply"))
    elif suffix == ".pcd":
        head = (
            "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n"
            f"COUNT 1 1 1\nWIDTH {len(pts)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(pts)}\nDATA ascii\n"
        )
        path.write_text(head + "\n".join(" ".join(f"{v:.6f}" for v in p) for p in pts) + "\n")
    elif suffix in (".xyz", ".txt"):
        np.savetxt(path, pts, fmt="%.6f")
    else:
        raise ValueError(f"point cloud: unsupported file type '{suffix}', expected .ply, .pcd, .xyz or .txt")
    return path


def voxel_spheres(points, resolution: float, radius: float | None = None, padding: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Sphere set (centres (S, P), radii (S,)) covering a point cloud (K, P) by the voxel method.

    Points are binned into cubic voxels of side ``resolution`` (m). Each occupied voxel gives
    one sphere at the centroid of its points with radius ``max(radius, r_cover) + padding``,
    where ``radius`` defaults to the voxel half-diagonal (resolution·√P/2) and r_cover is the
    distance from the centroid to the voxel's farthest point, so every input point lies inside
    a sphere. ``padding`` (m) inflates every sphere, e.g. for sensor noise."""
    pts = _check_points(points)
    if not (isinstance(resolution, (int, float)) and math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"voxel spheres: expected a finite resolution > 0 (m), got {resolution!r}")
    if radius is not None and not (math.isfinite(radius) and radius >= 0):
        raise ValueError(f"voxel spheres: expected radius >= 0 (m) or None, got {radius!r}")
    if not (math.isfinite(padding) and padding >= 0):
        raise ValueError(f"voxel spheres: expected padding >= 0 (m), got {padding!r}")
    P = pts.shape[1]
    if len(pts) == 0:
        return np.zeros((0, P)), np.zeros(0)
    base = resolution * math.sqrt(P) / 2 if radius is None else float(radius)
    cells = np.floor(pts / resolution).astype(np.int64)
    _, inverse, counts = np.unique(cells, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    S = len(counts)
    sums = np.zeros((S, P))
    np.add.at(sums, inverse, pts)
    centres = sums / counts[:, None]
    dist = np.linalg.norm(pts - centres[inverse], axis=1)
    cover = np.zeros(S)
    np.maximum.at(cover, inverse, dist)
    # 1e-9 relative slack keeps the farthest point inside despite round-off
    radii = np.maximum(base, cover * (1 + 1e-9) + 1e-12) + padding
    return centres, radii
