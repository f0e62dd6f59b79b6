r"""Compact body spheres fitted to a robot's collision geometry (meshes and primitives).

Each link's collision shapes (trimesh meshes in the link frame; :func:`fit_urdf` leaves out the
links that no joint moves) are sampled on their surface and, by winding numbers, in their interior. For each
sphere count two fits are tried and the one whose union has less volume outside the link's convex
hull is kept: k-means centres of the interior samples, refined (every sample goes to the sphere of
least power distance |p - c|² - r², each centre moves towards the centre of the smallest ball
around its samples, the radius reaches its farthest sample), and a medial-axis set cover (interior
samples with their distance to the surface plus a margin, picked greedily). Radii stop ``slack``
(m) short of the fit's samples, then grow until every sample of a four times denser surface
sampling lies within ``slack`` of the union. A total sphere ``budget`` is shared among the links
greedily, one sphere at a time to the link whose union's volume outside its convex hull shrinks
most.

The fit is checked, per link, on fresh samples (another seed):

* ``coverage_m``: the largest distance from a collision-surface sample to the sphere union;
* ``volume_ratio``: the union's volume (Monte Carlo, with its standard error) over the volume of
  the link's convex hull;
* ``overshoot_m``: how far the union's surface sticks out beyond the convex hull.

A hull of more than 200 vertices is replaced by the hull of 200 of them, chosen by farthest-point
sampling: it lies inside the exact hull, so the volume ratio and the overshoot read high, never low.

Example::

    import re
    from tgo.robot import find_example_robot_data
    from tgo.spheres import SphereFitConfig, fit_links, fit_urdf, link_geometry

    path = find_example_robot_data() / "robots/ur_description/urdf/ur5_robot.urdf"
    urdf = re.sub(r"<\?xml[^>]*\?>", "", path.read_text())   # the text, without its XML declaration
    fit = fit_urdf(urdf, base_dir=path.parent, config=SphereFitConfig(budget=6),
                   links=["forearm_link", "wrist_1_link"])   # default: every link, 40 spheres at most
    fit.body                          # tgo.BodySpheres in link frames
    fit.summary()["coverage_m"]       # figures per link and in all (see above)
    fit.write_yaml("spheres.yaml")    # the format that ``tgo plan --body-spheres`` reads

    geoms = link_geometry(urdf, base_dir=path.parent, links=["wrist_1_link"])  # {link: [(trimesh, T)]}
    fit_links(geoms, SphereFitConfig(per_link=3)).links[0].radii
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .robot import BodySpheres, CollisionShape, collision_shapes, load_collision_mesh

__all__ = [
    "DEFAULT_SPHERE_BUDGET",
    "FitLinks",
    "SphereFitConfig",
    "LinkFit",
    "SphereFit",
    "link_geometry",
    "fit_links",
    "fit_urdf",
    "fit_request",
    "static_links",
    "split_options",
    "distance_to_union",
    "winding_number",
    "record_fit",
]

# Spheres shared among all fitted links unless a budget is given (at least two per link; the links
# use fewer when an extra sphere would shrink no union by more than ``min_gain``).
DEFAULT_SPHERE_BUDGET = 40
# Options of the primitive covers (tgo.BodySpheres.from_urdf) that may sit beside the fit's.
COVER_OPTIONS = ("spacing", "box_cells", "mesh_pitch", "prune")
_BC_STEPS = 12  # Bădoiu–Clarkson steps per refinement round
_MAX_WINDING_FACES = 5000  # larger shapes are tested for containment as their convex hull
_WINDING_PAIRS = 2_000_000  # interior samples are fewer on large meshes: at most this many point-triangle pairs
_MIN_INTERIOR = 300
_MAX_HULL_VERTICES = 200  # larger hulls are replaced by the hull of 200 of their vertices (an inner hull)
_CANDIDATES = 300  # interior samples tried as sphere centres by the set cover
_SET_COVER_POINTS = 2000  # samples the set cover covers
_MARGINS = tuple(0.002 * 1.4**i for i in range(12))  # δ of the set cover, 2 mm .. 8 cm
_DENSE = 4  # the final radii reach surface samples this many times denser than the fit's


class FitLinks(str, enum.Enum):
    """Which links get fitted spheres: ``auto`` those with a mesh or a box among their collision
    shapes (spheres and cylinders alone keep their exact covers), ``all`` every link with
    collision geometry, ``none`` no link (meshes voxelized, boxes gridded, as
    :meth:`tgo.BodySpheres.from_urdf` with ``fit="none"``)."""

    AUTO = "auto"
    ALL = "all"
    NONE = "none"

    @classmethod
    def resolve(cls, value: "str | FitLinks") -> "FitLinks":
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"body spheres: unknown fit mode {value!r}, expected one of {[m.value for m in cls]}") from None


@dataclasses.dataclass(frozen=True)
class SphereFitConfig:
    """Settings of the sphere fit (lengths in metres, volumes in m³).

    ``budget``: spheres in total over the fitted links (default :data:`DEFAULT_SPHERE_BUDGET`, or
    two per fitted link if that is more);
    ``per_link``: exactly this many spheres per fitted link instead (overrides ``budget``);
    ``max_per_link``: the most spheres one link gets from a total budget;
    ``tolerance``: the coverage the fit is checked against (every surface sample within it);
    ``slack``: radii stop this short of their farthest fitting sample (less than ``tolerance``);
    ``min_gain``: a sphere from the budget goes to a link only if it shrinks its union by more;
    ``surface_samples`` / ``interior_samples`` / ``volume_samples``: per link;
    ``seed``: the fit's random numbers (the checks use ``seed + 1``);
    ``fit``: which links are fitted (:class:`FitLinks`)."""

    budget: int | None = None
    per_link: int | None = None
    max_per_link: int = 10
    tolerance: float = 0.005
    slack: float = 0.002
    min_gain: float = 2e-6
    surface_samples: int = 3000
    interior_samples: int = 1000
    volume_samples: int = 40000
    iterations: int = 20
    seed: int = 0
    fit: str = "auto"

    def __post_init__(self):
        for name in ("budget", "per_link"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1):
                raise ValueError(f"body spheres: expected {name} to be an integer >= 1, got {v!r}")
        for name in ("max_per_link", "surface_samples", "interior_samples", "volume_samples", "iterations"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"body spheres: expected {name} to be an integer >= 1, got {v!r}")
        for name in ("tolerance", "slack", "min_gain"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f"body spheres: expected {name} to be a finite number >= 0, got {v!r}")
        if self.slack >= self.tolerance > 0:
            raise ValueError(f"body spheres: expected slack < tolerance, got slack {self.slack} m, tolerance {self.tolerance} m")
        object.__setattr__(self, "fit", FitLinks.resolve(self.fit).value)

    @classmethod
    def from_mapping(cls, options: Mapping | None) -> "SphereFitConfig":
        """From a config block such as ``body_points: {budget: 30}``; unknown keys raise."""
        options = dict(options or {})
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(map(str, options)) - names)
        if unknown:
            raise ValueError(f"body spheres: unknown fit option(s) {unknown}, expected some of {sorted(names)}")
        return cls(**options)

    def total(self, links: int) -> int:
        """The total budget for ``links`` fitted links: ``budget``, or by default
        :data:`DEFAULT_SPHERE_BUDGET` and at least two spheres per link."""
        return max(DEFAULT_SPHERE_BUDGET, 2 * links) if self.budget is None else int(self.budget)


@dataclasses.dataclass(frozen=True)
class LinkFit:
    """The spheres of one link (link frame) and their checks (see the module docstring)."""

    link: str
    centres: np.ndarray  # (k, 3)
    radii: np.ndarray  # (k,)
    hull_volume: float
    union_volume: float
    union_volume_error: float  # one standard error of the Monte Carlo estimate
    coverage: float  # largest distance of a fresh surface sample to the union
    overshoot: float  # largest distance of the union's surface outside the convex hull

    @property
    def count(self) -> int:
        return len(self.radii)

    def summary(self) -> dict:
        return {"spheres": self.count, "coverage_m": round(self.coverage, 5),
                "hull_volume_m3": float(f"{self.hull_volume:.4g}"), "union_volume_m3": float(f"{self.union_volume:.4g}"),
                "volume_ratio": round(float(self.union_volume / max(self.hull_volume, 1e-12)), 3),
                "overshoot_m": round(self.overshoot, 4)}


@dataclasses.dataclass(frozen=True)
class SphereFit:
    """Fitted links and the spheres of the links left to their primitive covers (``others``)."""

    links: tuple[LinkFit, ...]
    others: BodySpheres | None
    config: SphereFitConfig

    @property
    def fitted(self) -> BodySpheres:
        links = tuple(f.link for f in self.links for _ in range(f.count))
        return BodySpheres(links, np.concatenate([f.centres for f in self.links] or [np.zeros((0, 3))]),
                           np.concatenate([f.radii for f in self.links] or [np.zeros(0)]))

    @property
    def body(self) -> BodySpheres:
        """Every link's spheres: the fitted ones, then the primitive covers."""
        fitted = self.fitted
        if self.others is None or not self.others.links:
            return fitted
        return BodySpheres(fitted.links + self.others.links, np.concatenate([fitted.offsets, self.others.offsets]),
                           np.concatenate([fitted.radii, self.others.radii]))

    def summary(self) -> dict:
        """Counts per link and the fit's figures, as ``tgo info`` prints them."""
        hull = sum(f.hull_volume for f in self.links)
        union = sum(f.union_volume for f in self.links)
        err = math.sqrt(sum(f.union_volume_error ** 2 for f in self.links))
        out = {"fitted_spheres": sum(f.count for f in self.links),
               "budget": self.config.per_link and f"{self.config.per_link} per link" or self.config.total(len(self.links)),
               "tolerance_m": self.config.tolerance}
        if self.links:
            out.update({"coverage_m": round(max(f.coverage for f in self.links), 5),
                        "volume_ratio": round(float(union / max(hull, 1e-12)), 3),
                        "volume_ratio_error": round(float(err / max(hull, 1e-12)), 3),
                        "overshoot_m": round(max(f.overshoot for f in self.links), 4)})
        out["per_link"] = {f.link: f.summary() for f in self.links}
        if self.others is not None and self.others.links:
            out["primitive_spheres"] = {l: self.others.links.count(l) for l in dict.fromkeys(self.others.links)}
        return out

    def write_yaml(self, path: str | Path) -> Path:
        """The spheres as ``{link: [{offset, radius}]}`` (:meth:`tgo.BodySpheres.load`), with the
        fit's figures as comments."""
        import yaml

        path = Path(path)
        s = self.summary()
        lines = ["# Body spheres, link frames, metres (tgo spheres). Edit freely; tgo plan --body-spheres reads this file.",
                 f"# fitted spheres: {s['fitted_spheres']}, budget {s['budget']}, coverage tolerance {s['tolerance_m']} m"]
        for link, f in s["per_link"].items():
            lines.append(f"# {link}: {f['spheres']} spheres, coverage {f['coverage_m']} m, union/hull volume "
                         f"{f['volume_ratio']}, overshoot {f['overshoot_m']} m")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(lines) + "\n" + yaml.safe_dump(self.body.to_spec(), sort_keys=False, default_flow_style=None))
        return path


def split_options(options: Mapping | None) -> tuple[SphereFitConfig, dict]:
    """Sphere options -> (the fit's config, the primitive-cover options ``spacing``,
    ``box_cells``, ``mesh_pitch``, ``prune`` of :meth:`tgo.BodySpheres.from_urdf`)."""
    options = dict(options or {})
    cover = {k: options.pop(k) for k in COVER_OPTIONS if k in options}
    return SphereFitConfig.from_mapping(options), cover


def fit_request(path: str | Path) -> dict | None:
    """The fit settings of a YAML file ``body_points: {budget: N, ...}``, or None when the file
    holds spheres (or is not a readable YAML mapping)."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    block = spec.get("body_points") if isinstance(spec, dict) else None
    if isinstance(block, dict) and block and not any(isinstance(v, (list, tuple)) for v in block.values()):
        return dict(block)  # settings; a mapping link -> [spheres] holds lists
    return None


# ---------------------------------------------------------------------- geometry
def _shape_mesh(sh: CollisionShape, base_dir, package_dirs):
    """The collision shape as a trimesh mesh in its own frame (URDF cylinders along z)."""
    import trimesh

    if sh.kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=3, radius=sh.params["radius"])
    if sh.kind == "cylinder":
        return trimesh.creation.cylinder(radius=sh.params["radius"], height=sh.params["length"], sections=48)
    if sh.kind == "box":
        return trimesh.creation.box(extents=np.abs(sh.params["size"]))
    return load_collision_mesh(sh, base_dir, package_dirs)


def link_geometry(urdf: str, base_dir: str | Path | None = None, package_dirs: Mapping[str, str | Path] | None = None,
                  links: Sequence[str] | None = None) -> dict[str, list[tuple]]:
    """``{link: [(trimesh.Trimesh, T (4, 4) link-frame transform), ...]}`` of a URDF's
    ``<collision>`` shapes (text), in document order; primitives become meshes."""
    out: dict[str, list[tuple]] = {}
    for sh in collision_shapes(urdf):
        if links is None or sh.link in set(links):
            out.setdefault(sh.link, []).append((_shape_mesh(sh, base_dir, package_dirs), sh.transform))
    return out


def _link_mesh(geoms: Sequence[tuple]):
    """The link's shapes in the link frame: (list of meshes, their convex hull)."""
    import trimesh

    meshes = []
    for mesh, T in geoms:
        m = mesh.copy()
        m.apply_transform(np.asarray(T, dtype=np.float64))
        meshes.append(m)
    vertices = np.concatenate([m.vertices for m in meshes])
    try:
        hull = trimesh.convex.convex_hull(vertices)
        if len(hull.vertices) > _MAX_HULL_VERTICES:  # a hull of its farthest-spread vertices: inside the exact one
            hull = trimesh.convex.convex_hull(hull.vertices[_farthest_points(hull.vertices, _MAX_HULL_VERTICES)])
        if not hull.volume > 0:
            raise ValueError("flat hull")
    except Exception:  # flat or degenerate geometry (qhull refuses it): its bounding box, 0.1 mm thick at least
        lo, hi = vertices.min(0), vertices.max(0)
        hull = trimesh.creation.box(extents=np.maximum(hi - lo, 1e-4))
        hull.apply_translation((lo + hi) / 2)
    return meshes, hull


def winding_number(mesh, pts: np.ndarray, chunk: int = 2_000_000) -> np.ndarray:
    """(n,) generalized winding number of a triangle mesh at each point (≈ 1 inside a closed
    mesh, ≈ 0 outside): the triangles' solid angles over 4π (Van Oosterom–Strackee), exact and
    deterministic, in chunks of at most ``chunk`` point-triangle pairs."""
    tri = np.asarray(mesh.triangles, dtype=np.float64)  # (F, 3, 3)
    centre = tri.reshape(-1, 3).mean(0)
    tri = (tri - centre).astype(np.float32)  # float32 after centring: solid angles to ~1e-6
    pts = (pts - centre).astype(np.float32)
    corners = [tri[:, j, i][None] for j in range(3) for i in range(3)]  # 9 x (1, F)
    out = np.zeros(len(pts))
    step = max(1, chunk // max(len(tri), 1))
    for s in range(0, len(pts), step):
        p = pts[s : s + step, :, None]  # (n, 3, 1)
        ax, ay, az, bx, by, bz, cx, cy, cz = (corners[k] - p[:, k % 3] for k in range(9))  # (n, F) each
        la, lb, lc = np.sqrt(ax * ax + ay * ay + az * az), np.sqrt(bx * bx + by * by + bz * bz), np.sqrt(cx * cx + cy * cy + cz * cz)
        num = ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)
        den = la * lb * lc + (ax * bx + ay * by + az * bz) * lc + (bx * cx + by * cy + bz * cz) * la \
            + (cx * ax + cy * ay + cz * az) * lb
        out[s : s + step] = np.arctan2(num, den).sum(1, dtype=np.float64) / (2 * math.pi)
    return out


def _farthest_points(points: np.ndarray, n: int) -> np.ndarray:
    """Indices of n points chosen by farthest-point sampling from the first (deterministic)."""
    idx = [0]
    d = np.linalg.norm(points - points[0], axis=1)
    for _ in range(n - 1):
        idx.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(points - points[idx[-1]], axis=1))
    return np.asarray(idx)


def _inside(meshes, hull, pts: np.ndarray) -> np.ndarray:
    """(n,) bool: inside any shape, by winding number (a shape that is not watertight, or has
    more than ``_MAX_WINDING_FACES`` triangles, counts as its convex hull)."""
    inside = np.zeros(len(pts), dtype=bool)
    outside_hull = _plane_distance(hull, pts) > 0
    for m in meshes:
        solid = m if m.is_watertight and len(m.faces) <= _MAX_WINDING_FACES else m.convex_hull
        todo = ~inside & ~outside_hull
        if todo.any():
            inside[todo] |= np.abs(winding_number(solid, pts[todo])) > 0.5
    return inside


def _samples(meshes, hull, n_surface: int, n_interior: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Surface samples (n_surface, 3) spread over the shapes by area, and up to n_interior
    interior samples (rejection sampling in the bounding box)."""
    import trimesh

    areas = np.array([m.area for m in meshes])
    if not areas.sum() > 0:
        raise ValueError("body spheres: a link's collision meshes have no surface area")
    counts = np.maximum(1, np.round(n_surface * areas / areas.sum()).astype(int))
    surface = np.concatenate([trimesh.sample.sample_surface(m, int(c), seed=int(rng.integers(2**31)))[0]
                              for m, c in zip(meshes, counts)])
    lo, hi = hull.bounds
    fill = max(hull.volume / max(np.prod(hi - lo), 1e-18), 1e-3)
    faces = sum(len(m.faces) for m in meshes)
    n_interior = min(n_interior, max(_MIN_INTERIOR, int(_WINDING_PAIRS / max(faces, 1))))  # bounded work on large meshes
    interior = np.zeros((0, 3))
    for _ in range(4):
        box = rng.uniform(lo, hi, (int(min(1.5 * n_interior / fill, 200000)), 3))
        interior = np.concatenate([interior, box[_inside(meshes, hull, box)]])[:n_interior]
        if len(interior) >= n_interior:
            break
    return surface, interior


def distance_to_union(points: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(n,) distance of each point to the union of spheres (0 inside), exact."""
    from scipy.spatial.distance import cdist

    return np.maximum((cdist(points, centres) - radii[None]).min(1), 0.0)


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    th = math.pi * (1 + 5**0.5) * i
    return np.stack([r * np.cos(th), r * np.sin(th), z], 1)


def _union_volume(centres, radii, n: int, rng, hull=None) -> tuple[float, float]:
    """Monte Carlo volume of a union of spheres (of its part outside ``hull``, if given) and its
    standard error, from uniform samples in the union's bounding box."""
    lo, hi = (centres - radii[:, None]).min(0), (centres + radii[:, None]).max(0)
    box = np.prod(hi - lo)
    pts = rng.uniform(lo, hi, (n, 3))
    hit = distance_to_union(pts, centres, radii) <= 0
    if hull is not None:
        hit[hit] = _plane_distance(hull, pts[hit]) > 0
    p = float(hit.mean())
    return box * p, box * math.sqrt(max(p * (1 - p), 1.0 / n) / n)


def _plane_distance(hull, pts: np.ndarray) -> np.ndarray:
    """(n,) largest signed distance to the hull's facet planes (> 0 outside the convex hull)."""
    offsets = (hull.face_normals * hull.triangles[:, 0]).sum(1)
    return (pts @ hull.face_normals.T - offsets[None]).max(1)


def _overshoot(centres, radii, hull, per_sphere: int = 400) -> float:
    """Largest distance of the union's surface outside the convex hull."""
    import trimesh

    dirs = _fibonacci_sphere(per_sphere)
    pts = (centres[:, None] + radii[:, None, None] * dirs[None]).reshape(-1, 3)
    own = np.repeat(np.arange(len(radii)), per_sphere)
    from scipy.spatial.distance import cdist

    d = cdist(pts, centres) - radii[None]
    d[np.arange(len(pts)), own] = np.inf
    on_union = d.min(1) >= -1e-12  # not inside another sphere
    out = pts[on_union][_plane_distance(hull, pts[on_union]) > 0]
    if len(out) == 0:
        return 0.0
    _, dist, _ = trimesh.proximity.closest_point(hull, out)
    return float(dist.max())


# ---------------------------------------------------------------------- the fit
def _kmeans(points: np.ndarray, k: int, rng, iterations: int = 20) -> np.ndarray:
    """k-means++ seeding then Lloyd iterations; (k', 3) centres (k' <= k for few points)."""
    k = min(k, len(points))
    centres = [points[rng.integers(len(points))]]
    d2 = np.sum((points - centres[0]) ** 2, 1)
    for _ in range(1, k):
        if d2.sum() <= 0:
            break
        centres.append(points[rng.choice(len(points), p=d2 / d2.sum())])
        d2 = np.minimum(d2, np.sum((points - centres[-1]) ** 2, 1))
    c = np.asarray(centres)
    for _ in range(iterations):
        lab = np.argmin(np.sum((points[:, None] - c[None]) ** 2, -1), 1)
        sums = np.zeros_like(c)
        np.add.at(sums, lab, points)
        cnt = np.bincount(lab, minlength=len(c))
        c = np.where(cnt[:, None] > 0, sums / np.maximum(cnt, 1)[:, None], c)
    return c


def _fit_k(cover: np.ndarray, interior: np.ndarray, k: int, cfg: SphereFitConfig, rng) -> tuple[np.ndarray, np.ndarray]:
    """k spheres (or fewer) whose radii + slack reach every point of ``cover``, refined to a small
    Σ r³: each point goes to the sphere of least power distance |p - c|² - r², then each centre moves to
    the centre of the smallest ball around its points (Bădoiu–Clarkson steps towards the
    farthest point, all spheres at once)."""
    from scipy import ndimage
    from scipy.spatial.distance import cdist

    c = _kmeans(interior if len(interior) >= k else cover, k, rng).copy()
    r = np.zeros(len(c))
    best = None
    for _ in range(cfg.iterations):
        d = cdist(cover, c)  # (n, k)
        lab = np.argmin(d * d - r[None] ** 2, 1)  # power distance: the sphere it sticks out of least
        used = np.bincount(lab, minlength=len(c)) > 0
        r = np.zeros(len(c))
        np.maximum.at(r, lab, d[np.arange(len(cover)), lab])
        cost = float(np.sum(r ** 3))
        if best is None or cost < best[0] * (1 - 1e-4):
            best, stale = (cost, c[used].copy(), r[used].copy()), 0
        else:
            stale += 1
            if stale >= 4:
                break
        ids = np.flatnonzero(used)
        for i in range(_BC_STEPS):  # smallest enclosing balls of the current assignment
            dd = np.linalg.norm(cover - c[lab], axis=1)  # (n,) to the own centre
            far = np.asarray(ndimage.maximum_position(dd, lab, ids)).reshape(-1)  # each sphere's farthest point
            c[ids] += (cover[far] - c[ids]) / (i + 2)
        dd = np.linalg.norm(cover - c[lab], axis=1)
        r = np.zeros(len(c))
        np.maximum.at(r, lab, dd)
    _, c, r = best
    return c, np.maximum(r - cfg.slack, 0.0)


def _set_cover(cover: np.ndarray, interior: np.ndarray, surface: np.ndarray, counts: Sequence[int], slack: float, rng) -> dict:
    """Medial-axis style fits: candidate spheres centred on interior samples with radius their
    distance to the surface plus a margin δ; a greedy set cover picks, for each δ of a geometric
    grid, the candidates that reach the most uncovered points. Returns {k: (centres, radii less
    ``slack``)} for the smallest δ whose cover needs at most k spheres."""
    from scipy.spatial import cKDTree
    from scipy.spatial.distance import cdist

    if len(interior) == 0:
        return {}
    idx = rng.choice(len(interior), min(_CANDIDATES, len(interior)), replace=False)
    cand = interior[idx]
    depth = cKDTree(surface).query(cand)[0]  # (M,) distance to the surface
    cover = cover[rng.choice(len(cover), min(_SET_COVER_POINTS, len(cover)), replace=False)]  # the final radii grow anyway
    dist = cdist(cand, cover)  # (M, n)
    out: dict = {}
    kmax = max(counts)
    for delta in _MARGINS:
        reach = dist <= (depth + delta)[:, None]
        left = np.ones(len(cover), dtype=bool)
        picked = []
        while left.any() and len(picked) < kmax:
            i = int(np.argmax(reach[:, left].sum(1)))
            picked.append(i)
            left &= ~reach[i]
        if left.any():
            continue
        for k in counts:
            if k >= len(picked) and k not in out:
                out[k] = (cand[picked], np.maximum(depth[picked] + delta - slack, 0.0))
        if len(picked) <= min(counts):
            break
    return out


def _grow(points: np.ndarray, c: np.ndarray, r: np.ndarray, slack: float) -> np.ndarray:
    """Radii grown so that every point lies within ``slack`` of the union: a point farther out
    widens the sphere it is nearest to the surface of."""
    from scipy.spatial.distance import cdist

    gap = cdist(points, c) - r[None]  # (n, k)
    j = np.argmin(gap, 1)
    need = gap[np.arange(len(points)), j] - slack
    out = r.copy()
    np.maximum.at(out, j[need > 0], r[j[need > 0]] + need[need > 0])
    return out


class _LinkFitter:
    """One link's samples and its fits by sphere count, computed when first asked for."""

    def __init__(self, link: str, geoms: Sequence[tuple], cfg: SphereFitConfig, counts: Sequence[int]):
        self.link, self.cfg, self.counts = link, cfg, list(counts)
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, *link.encode()]))
        self.meshes, self.hull = _link_mesh(geoms)
        self.surface, self.interior = _samples(self.meshes, self.hull, cfg.surface_samples, cfg.interior_samples, rng)
        self.cover = np.concatenate([self.surface, self.interior])
        self.dense, _ = _samples(self.meshes, self.hull, _DENSE * cfg.surface_samples, 0, rng)
        self._covers: dict | None = None
        self._fits: dict = {}

    def fit(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(centres, radii, the union's volume outside the convex hull) of the better of the
        k-means and the set-cover fit with at most k spheres."""
        if k not in self._fits:
            cfg, seed = self.cfg, [self.cfg.seed, *self.link.encode()]
            if self._covers is None:
                self._covers = _set_cover(self.cover, self.interior, self.surface, self.counts, cfg.slack,
                                          np.random.default_rng([seed[0], 3, *seed[1:]]))
            tries = [_fit_k(self.cover, self.interior, k, cfg, np.random.default_rng([seed[0], k, *seed[1:]]))]
            if k in self._covers:
                tries.append(self._covers[k])
            for c, r in tries:  # both already stop ``slack`` short of their samples
                r = _grow(self.dense, c, r, cfg.slack)
                excess, _ = _union_volume(c, r, cfg.volume_samples // 8, np.random.default_rng([cfg.seed, 7, k]), self.hull)
                if k not in self._fits or excess < self._fits[k][2]:
                    self._fits[k] = (c, r, excess)
        return self._fits[k]


def _check(link, c, r, meshes, hull, cfg) -> LinkFit:
    """The link's figures from fresh samples (seed + 1)."""
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed + 1, *link.encode()]))
    surface, _ = _samples(meshes, hull, 2 * cfg.surface_samples, 0, rng)
    c, r = c.copy(), r.copy()
    c.setflags(write=False)
    r.setflags(write=False)
    vol, err = _union_volume(c, r, cfg.volume_samples, rng)
    return LinkFit(link, c, r, float(hull.volume), float(vol), float(err), float(distance_to_union(surface, c, r).max()),
                   _overshoot(c, r, hull))


def fit_links(geometry: Mapping[str, Sequence[tuple]], config: SphereFitConfig | None = None) -> SphereFit:
    """Fit spheres to each link of ``geometry`` ``{link: [(trimesh.Trimesh, T (4, 4)), ...]}``
    (meshes in their own frame, T their pose in the link frame; see :func:`link_geometry`).

    With ``config.per_link`` every link gets that many spheres; otherwise the total
    ``config.budget`` is shared: each link starts with one sphere and the next sphere goes to the
    link whose union's volume outside the link's convex hull it shrinks most, while that exceeds
    ``min_gain``."""
    cfg = config or SphereFitConfig()
    links = [l for l, g in geometry.items() if len(g)]
    if not links:
        return SphereFit((), None, cfg)
    if cfg.per_link is not None:
        counts = {l: [cfg.per_link] for l in links}
    else:
        total = cfg.total(len(links))
        if total < len(links):
            raise ValueError(f"body spheres: a budget of {total} spheres is less than one per fitted link ({len(links)} links)")
        top = min(cfg.max_per_link, total - len(links) + 1)
        counts = {l: list(range(1, top + 1)) for l in links}
    fitters = {l: _LinkFitter(l, geometry[l], cfg, counts[l]) for l in links}
    chosen = {l: counts[l][0] for l in links}
    best = {l: fitters[l].fit(chosen[l]) for l in links}  # the least excess with at most chosen[l] spheres
    if cfg.per_link is None:
        spare = total - len(links)
        while spare > 0:
            gains = {}
            for l in links:
                if chosen[l] + 1 in counts[l]:
                    gains[l] = best[l][2] - min(best[l][2], fitters[l].fit(chosen[l] + 1)[2])
            if not gains:
                break
            l = max(gains, key=gains.get)
            if gains[l] <= cfg.min_gain:
                break
            chosen[l] += 1
            spare -= 1
            if fitters[l].fit(chosen[l])[2] < best[l][2]:
                best[l] = fitters[l].fit(chosen[l])
    out = []
    for l in links:
        c, r, _ = best[l]
        out.append(_check(l, c, r, fitters[l].meshes, fitters[l].hull, cfg))
    return SphereFit(tuple(out), None, cfg)


def static_links(urdf: str) -> list[str]:
    """Links that no joint moves: the root link and those fixed to it (text URDF)."""
    from .robot import _parse_urdf

    root = _parse_urdf(urdf)
    joints = [(j.find("parent"), j.find("child"), j.get("type")) for j in root.findall("joint")]
    joints = [(p.get("link"), c.get("link"), t) for p, c, t in joints if p is not None and c is not None]
    children = {c for _, c, _ in joints}
    static = [l.get("name") for l in root.findall("link") if l.get("name") not in children][:1]
    grew = True
    while grew:
        grew = False
        for p, c, t in joints:
            if t == "fixed" and p in static and c not in static:
                static.append(c)
                grew = True
    return static


def fit_urdf(urdf: str | bytes, base_dir: str | Path | None = None, package_dirs: Mapping[str, str | Path] | Sequence | None = None,
             config: SphereFitConfig | None = None, links: Sequence[str] | None = None, **cover_options) -> SphereFit:
    """Body spheres for a URDF (text): the links that ``config.fit`` selects are fitted
    (:func:`fit_links`), the others keep the primitive covers of :meth:`tgo.BodySpheres.from_urdf`
    (``cover_options``: ``spacing``, ``box_cells``, ``mesh_pitch``). Links that no joint moves
    (:func:`static_links`, e.g. the base) get no spheres: they are not part of the moving body
    (:class:`tgo.Robot` would drop their spheres) and use none of the budget. The last few fits
    are kept: the same text, folders and settings give the same fit, computed once."""
    cfg = config or SphereFitConfig()
    folders = package_dirs.items() if isinstance(package_dirs, Mapping) else (package_dirs or ())
    key = (urdf, str(base_dir), tuple(sorted(str(f) for f in folders)), cfg,
           None if links is None else tuple(links), tuple(sorted(cover_options.items())))
    if key not in _FIT_CACHE:
        while len(_FIT_CACHE) >= _FIT_CACHE_SIZE:
            _FIT_CACHE.pop(next(iter(_FIT_CACHE)))
        _FIT_CACHE[key] = _fit_urdf(urdf, base_dir, package_dirs, cfg, links, cover_options)
    return _FIT_CACHE[key]


_FIT_CACHE: dict = {}  # the same URDF, folder and settings give the same (seeded) fit
_FIT_CACHE_SIZE = 8


def _fit_urdf(urdf, base_dir, package_dirs, cfg: SphereFitConfig, links, cover_options) -> SphereFit:
    mode = FitLinks.resolve(cfg.fit)
    static = set(static_links(urdf))
    shapes = [sh for sh in collision_shapes(urdf) if (links is None or sh.link in set(links)) and sh.link not in static]
    kinds: dict[str, set[str]] = {}
    for sh in shapes:
        kinds.setdefault(sh.link, set()).add(sh.kind)
    if mode is FitLinks.ALL:
        chosen = list(kinds)
    elif mode is FitLinks.AUTO:
        chosen = [l for l, k in kinds.items() if k & {"mesh", "box"}]
    else:
        chosen = []
    rest = [l for l in kinds if l not in set(chosen)]
    fit = fit_links(link_geometry(urdf, base_dir, package_dirs, chosen), cfg) if chosen else SphereFit((), None, cfg)
    others = None
    if rest:
        others = BodySpheres.from_urdf(urdf, links=rest, base_dir=base_dir, package_dirs=package_dirs, fit="none", **cover_options)
    if not chosen and not rest:
        on_static = sorted({sh.link for sh in collision_shapes(urdf)} & static)
        if on_static:
            raise ValueError(f"body points: every collision shape is on a link that no joint moves ({on_static})")
        raise ValueError("body points: the URDF has no collision shapes" + (f" on links {list(links)}" if links else ""))
    return SphereFit(fit.links, others, cfg)


# ---------------------------------------------------------------------- recording
def record_fit(fit: SphereFit, geometry: Mapping[str, Sequence[tuple]], frames: Mapping[str, np.ndarray], path: str | Path) -> Path:
    """An ``.rrd`` of the spheres over the collision meshes: ``world/links/{link}`` carries the
    link's pose ``frames[link]`` (4, 4), with ``/collision`` (the link's meshes, ``Mesh3D``) and
    ``/spheres`` (``Ellipsoids3D``) in the link frame."""
    import rerun as rr

    from .recording import Recording

    body = fit.body
    names = np.asarray(body.links)
    with Recording(path, recording_name="tgo body spheres") as rec:
        for link in dict.fromkeys([*geometry, *body.links]):
            T = np.asarray(frames.get(link, np.eye(4)), dtype=np.float64)
            ent = f"world/links/{link}"
            rec.stream.log(ent, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]), static=True)
            for i, (mesh, M) in enumerate(geometry.get(link, ())):
                m = mesh.copy()
                m.apply_transform(np.asarray(M, dtype=np.float64))
                rec.stream.log(f"{ent}/collision/{i}", rr.Mesh3D(vertex_positions=m.vertices.astype(np.float32),
                               triangle_indices=m.faces.astype(np.uint32), vertex_normals=m.vertex_normals.astype(np.float32),
                               albedo_factor=(170, 170, 190, 255)), static=True)
            mask = names == link
            if mask.any():
                rec.stream.log(f"{ent}/spheres", rr.Ellipsoids3D(centers=body.offsets[mask], radii=body.radii[mask],
                               colors=[(230, 120, 30, 110)], fill_mode=rr.components.FillMode.Solid), static=True)
    return Path(path)
