"""Body spheres: spheres fixed in a robot's link frames, the body that collision costs check.

:class:`BodySpheres` are given explicitly (a list of spheres/segments per link, or a YAML file of
them) or derived from a URDF's ``<collision>`` shapes (:meth:`BodySpheres.from_urdf`): spheres stay
spheres, cylinders become chains of spheres, boxes are covered by a grid of spheres and meshes are
covered through trimesh voxels (:mod:`tgo.robot.spheres.primitive_covers`), or a compact set is fitted
(:mod:`tgo.robot.spheres.fit`).

Example::

    from tgo.robot.spheres.body_spheres import BodySpheres
    body = BodySpheres.from_link_spheres({"link2": [{"offset": [0.2, 0, 0], "radius": 0.05},
                                                    {"start": [0, 0, 0], "end": [0.4, 0, 0], "count": 4, "radius": 0.04}]})
    body.links, body.radii                 # 5 spheres on link2
    body.to_spec()                         # the YAML form that BodySpheres.load reads
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import yaml

from tgo.robot.spheres.primitive_covers import cover_shape
from tgo.robot.urdf import collision_shapes

__all__ = ["BodySpheres"]


@dataclasses.dataclass(frozen=True)
class BodySpheres:
    """Spheres fixed in link frames: ``links[u]``, ``offsets[u]`` (3,) in metres, ``radii[u]``."""

    links: tuple[str, ...]
    offsets: np.ndarray  # (U, 3)
    radii: np.ndarray  # (U,)

    def __post_init__(self):
        offsets = np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3)
        radii = np.asarray(self.radii, dtype=np.float64).reshape(-1)
        if not (len(self.links) == offsets.shape[0] == radii.shape[0]):
            raise ValueError(
                f"body spheres: expected equal counts of links, offsets and radii, got "
                f"{len(self.links)}, {offsets.shape[0]}, {radii.shape[0]}"
            )
        if not np.all(np.isfinite(offsets)) or not np.all(np.isfinite(radii)):
            raise ValueError("body spheres: offsets and radii must be finite")
        if np.any(radii < 0):
            bad = int(np.flatnonzero(radii < 0)[0])
            raise ValueError(f"body spheres: expected radii >= 0, got radius {radii[bad]} for point {bad} on '{self.links[bad]}'")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "radii", radii)

    @classmethod
    def from_spec(cls, spec: Sequence[dict]) -> "BodySpheres":
        """Build from a list of entries, each either a single sphere
        ``{link, offset: [x, y, z], radius}`` or a segment ``{link, start, end, count, radius}``
        that places ``count`` spheres evenly on (start, end]."""
        links, offsets, radii = [], [], []
        for i, entry in enumerate(spec):
            if "link" not in entry or "radius" not in entry:
                raise ValueError(f"body spheres entry {i}: expected keys 'link' and 'radius', got {sorted(entry)}")
            if "offset" in entry:
                pts = np.asarray(entry["offset"], dtype=np.float64).reshape(1, 3)
            elif {"start", "end", "count"} <= set(entry):
                start = np.asarray(entry["start"], dtype=np.float64)
                end = np.asarray(entry["end"], dtype=np.float64)
                count = int(entry["count"])
                if count < 1:
                    raise ValueError(f"body spheres entry {i}: expected count >= 1, got {count}")
                frac = np.arange(1, count + 1, dtype=np.float64)[:, None] / count
                pts = start + frac * (end - start)
            else:
                raise ValueError(f"body spheres entry {i}: expected 'offset' or 'start'/'end'/'count', got {sorted(entry)}")
            links += [str(entry["link"])] * len(pts)
            offsets.append(pts)
            radii += [float(entry["radius"])] * len(pts)
        return cls(tuple(links), np.concatenate(offsets, 0), np.asarray(radii))

    @classmethod
    def from_link_spheres(cls, mapping: Mapping[str, Sequence[dict]]) -> "BodySpheres":
        """Build from ``{link: [entry, ...]}`` where each entry is ``{offset, radius}`` or a segment
        ``{start, end, count, radius}`` (as in :meth:`from_spec`, without the ``link`` key)."""
        spec = []
        for link, entries in mapping.items():
            if not isinstance(entries, (list, tuple)):
                raise ValueError(f"body spheres: expected a list of spheres for link '{link}', got {type(entries).__name__}")
            spec += [{**dict(e), "link": link} for e in entries]
        if not spec:
            raise ValueError("body spheres: expected at least one sphere, got an empty mapping")
        return cls.from_spec(spec)

    @classmethod
    def load(cls, path: str | Path) -> "BodySpheres":
        """Read a YAML file: a list of :meth:`from_spec` entries, a dict with key ``body_spheres``
        holding such a list, or a mapping ``{link: [spheres]}`` (:meth:`from_link_spheres`)."""
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"body spheres: YAML file not found: {path}")
        spec = yaml.safe_load(path.read_text())
        if isinstance(spec, dict) and "body_spheres" in spec:
            spec = spec["body_spheres"]
        if isinstance(spec, dict):
            return cls.from_link_spheres(spec)
        if isinstance(spec, list):
            return cls.from_spec(spec)
        raise ValueError(f"body spheres: {path}: expected a list of spheres or a mapping link -> spheres, got {type(spec).__name__}")

    @classmethod
    def from_urdf(
        cls,
        urdf: str,
        links: Sequence[str] | None = None,
        spacing: float = 0.5,
        box_cells: int = 2,
        mesh_pitch: float = 0.02,
        base_dir: str | Path | None = None,
        package_dirs: Mapping[str, str | Path] | Sequence[str | Path] | None = None,
        prune: bool = True,
    ) -> "BodySpheres":
        """Spheres covering every ``<collision>`` shape of a URDF (text), in link frames.

        * ``sphere``: kept as is;
        * ``cylinder`` (radius r, length L): a chain of n = ceil(L / (spacing·r)) spheres on the
          axis at the centres of n equal slices, radius sqrt(r² + (L/2n)²), so every slice (and
          thus the whole cylinder, caps included) lies inside its sphere;
        * ``box``: a grid of cells (at most ``box_cells`` per unit of the smallest side along each
          axis), one sphere per cell centred on it with the cell's half-diagonal as radius;
        * ``mesh``: loaded with trimesh and covered by cubic voxels of side ``mesh_pitch``: a voxel
          is kept if its centre is inside the mesh or within the half-diagonal of the surface, and
          gets a sphere of the half-diagonal's radius (every point of the solid lies in such a
          voxel; the grid has at most ``MESH_MAX_VOXELS`` cells, a coarser pitch for a larger
          mesh). Mesh files are found relative to ``base_dir``; ``package://name/...`` through
          :func:`tgo.robot.packages.package_roots` (``package_dirs``: ``{name: folder}`` or a list of folders).

        ``links`` restricts the result to those links. With ``prune``, spheres that lie inside
        another sphere of the same link are dropped. Links that cannot move are not dropped here
        (:class:`Robot` does that). A compact set fitted to the meshes instead is
        :func:`tgo.robot.spheres.fit.fit_urdf`, which covers the links it does not fit with these."""
        if not spacing > 0:
            raise ValueError(f"body spheres: expected spacing > 0, got {spacing}")
        shapes = collision_shapes(urdf)
        if links is not None:
            shapes = [sh for sh in shapes if sh.link in set(links)]
        out_links, centres, radii = [], [], []
        for sh in shapes:
            c, r = cover_shape(sh, spacing, box_cells, mesh_pitch, base_dir, package_dirs)
            out_links += [sh.link] * len(r)
            centres.append(c)
            radii.append(r)
        if not out_links:
            raise ValueError("body spheres: the URDF has no collision shapes" + (f" on links {list(links)}" if links else ""))
        body = cls(tuple(out_links), np.concatenate(centres, 0), np.concatenate(radii, 0))
        return body.pruned() if prune else body

    def pruned(self, tol: float = 1e-9) -> "BodySpheres":
        """Drop spheres contained in another sphere of the same link (the first of equal ones stays).
        Pairs are compared a block of rows at a time (about 4M pairs), so memory stays bounded."""
        keep = np.ones(len(self.links), dtype=bool)
        links = np.asarray(self.links)
        for link in dict.fromkeys(self.links):
            idx = np.flatnonzero(links == link)
            c, r = self.offsets[idx], self.radii[idx]
            rows = max(1, (1 << 22) // len(idx))
            for start in range(0, len(idx), rows):
                ca, ra = c[start : start + rows], r[start : start + rows]
                dist = np.sqrt(np.maximum(((ca[:, None] - c[None]) ** 2).sum(-1), 0.0))  # (rows, n)
                inside = dist + ra[:, None] <= r[None, :] + tol  # [i, j]: sphere start+i inside sphere j
                inside[np.arange(len(ca)), start + np.arange(len(ca))] = False
                rows_inside = [np.flatnonzero(row) for row in inside]
                for a, hits in enumerate(rows_inside, start):
                    for b in hits:
                        # i inside j: drop i, unless they are equal (j inside i too) and i comes first
                        equal = np.linalg.norm(c[a] - c[b]) + r[b] <= r[a] + tol
                        if keep[idx[b]] and not (equal and a < b):
                            keep[idx[a]] = False
                            break
        return self.subset(keep)

    def subset(self, mask) -> "BodySpheres":
        """The spheres selected by a boolean mask (U,) or index array."""
        idx = np.arange(len(self.links))[np.asarray(mask)]
        return BodySpheres(tuple(self.links[i] for i in idx), self.offsets[idx], self.radii[idx])

    def replace_links(self, other: "BodySpheres") -> "BodySpheres":
        """These spheres with every link that ``other`` names replaced by ``other``'s spheres."""
        mine = [i for i, l in enumerate(self.links) if l not in set(other.links)]
        kept = self.subset(np.asarray(mine, dtype=np.int64))
        return BodySpheres(
            kept.links + other.links, np.concatenate([kept.offsets, other.offsets]), np.concatenate([kept.radii, other.radii])
        )

    def to_spec(self) -> dict[str, list[dict]]:
        """``{link: [{offset, radius}, ...]}``, the YAML override format of :meth:`load`."""
        out: dict[str, list[dict]] = {}
        for l, o, r in zip(self.links, self.offsets, self.radii):
            out.setdefault(l, []).append({"offset": [float(v) for v in o], "radius": float(r)})
        return out
