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

The hull is that of :mod:`tgo.robot.spheres.link_geometry` (an inner hull for a link of many vertices).

Example::

    from tgo.robot.packages import find_example_robot_data
    from tgo.robot.spheres.fit import SphereFitConfig, fit_links, fit_urdf, link_geometry

    path = find_example_robot_data() / "robots/ur_description/urdf/ur5_robot.urdf"
    urdf = path.read_text()
    fit = fit_urdf(urdf, base_dir=path.parent, config=SphereFitConfig(budget=6),
                   links=["forearm_link", "wrist_1_link"])   # default: every link, 40 spheres at most
    fit.body                          # tgo.BodySpheres in link frames
    fit.summary()["coverage_m"]       # figures per link and in all (see above)
    fit.write_yaml("spheres.yaml")    # the format that ``tgo plan --body-spheres`` reads

    geoms = link_geometry(urdf, base_dir=path.parent, links=["wrist_1_link"])  # {link: [(trimesh, T)]}
    fit_links(geoms, SphereFitConfig(per_link=3)).links[0].radii
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from tgo.robot.spheres.body_spheres import BodySpheres
from tgo.robot.spheres.fit_cache import cache_folder, cache_key, cached_fit
from tgo.robot.spheres.fit_result import DEFAULT_SPHERE_BUDGET, FitLinks, LinkFit, SphereFit, SphereFitConfig
from tgo.robot.spheres.link_geometry import distance_to_union, link_geometry, link_mesh, overshoot, sample_link, union_volume
from tgo.robot.spheres.k_spheres import fit_k, grow, set_cover
from tgo.robot.urdf import collision_shapes, static_links

__all__ = [
    "DEFAULT_SPHERE_BUDGET",
    "FitLinks",
    "SphereFitConfig",
    "LinkFit",
    "SphereFit",
    "link_geometry",
    "fit_links",
    "fit_urdf",
    "forget_fits",
    "fit_request",
    "split_options",
]

# Options of the primitive covers (tgo.BodySpheres.from_urdf) that may sit beside the fit's.
COVER_OPTIONS = ("spacing", "box_cells", "mesh_pitch", "prune")
_DENSE = 4  # the final radii reach surface samples this many times denser than the fit's


def split_options(options: Mapping | None) -> tuple[SphereFitConfig, dict]:
    """Sphere options -> (the fit's config, the primitive-cover options ``spacing``,
    ``box_cells``, ``mesh_pitch``, ``prune`` of :meth:`tgo.BodySpheres.from_urdf`)."""
    options = dict(options or {})
    cover = {k: options.pop(k) for k in COVER_OPTIONS if k in options}
    return SphereFitConfig.from_mapping(options), cover


def fit_request(path: str | Path) -> dict | None:
    """The fit settings of a YAML file ``body_spheres: {budget: N, ...}``, or None when the file
    holds spheres (or is not a readable YAML mapping)."""
    import yaml

    path = Path(path)
    try:
        spec = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return None
    block = spec.get("body_spheres") if isinstance(spec, dict) else None
    if isinstance(block, dict) and block and not any(isinstance(v, (list, tuple)) for v in block.values()):
        return dict(block)  # settings; a mapping link -> [spheres] holds lists
    return None


# ---------------------------------------------------------------------- the fit
class _LinkFitter:
    """One link's samples and its fits by sphere count, computed when first asked for."""

    def __init__(self, link: str, geoms: Sequence[tuple], cfg: SphereFitConfig, counts: Sequence[int]):
        self.link, self.cfg, self.counts = link, cfg, list(counts)
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, *link.encode()]))
        self.meshes, self.hull = link_mesh(geoms)
        self.surface, self.interior = sample_link(self.meshes, self.hull, cfg.surface_samples, cfg.interior_samples, rng)
        self.cover = np.concatenate([self.surface, self.interior])
        self.dense, _ = sample_link(self.meshes, self.hull, _DENSE * cfg.surface_samples, 0, rng)
        self._covers: dict | None = None
        self._fits: dict = {}

    def fit(self, k: int) -> tuple[np.ndarray, np.ndarray, float]:
        """(centres, radii, the union's volume outside the convex hull) of the better of the
        k-means and the set-cover fit with at most k spheres."""
        if k not in self._fits:
            cfg, seed = self.cfg, [self.cfg.seed, *self.link.encode()]
            if self._covers is None:
                self._covers = set_cover(self.cover, self.interior, self.surface, self.counts, cfg.slack,
                                          np.random.default_rng([seed[0], 3, *seed[1:]]))
            tries = [fit_k(self.cover, self.interior, k, np.random.default_rng([seed[0], k, *seed[1:]]), cfg.iterations, cfg.slack)]
            if k in self._covers:
                tries.append(self._covers[k])
            for c, r in tries:  # both already stop ``slack`` short of their samples
                r = grow(self.dense, c, r, cfg.slack)
                excess, _ = union_volume(c, r, cfg.volume_samples // 8, np.random.default_rng([cfg.seed, 7, k]), self.hull)
                if k not in self._fits or excess < self._fits[k][2]:
                    self._fits[k] = (c, r, excess)
        return self._fits[k]


def _check(link, c, r, meshes, hull, cfg) -> LinkFit:
    """The link's figures from fresh samples (seed + 1)."""
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed + 1, *link.encode()]))
    surface, _ = sample_link(meshes, hull, 2 * cfg.surface_samples, 0, rng)
    c, r = c.copy(), r.copy()
    c.setflags(write=False)
    r.setflags(write=False)
    vol, err = union_volume(c, r, cfg.volume_samples, rng)
    return LinkFit(link, c, r, float(hull.volume), float(vol), float(err), float(distance_to_union(surface, c, r).max()),
                   overshoot(c, r, hull))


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


def fit_urdf(urdf: str | bytes, base_dir: str | Path | None = None, package_dirs: Mapping[str, str | Path] | Sequence | None = None,
             config: SphereFitConfig | None = None, links: Sequence[str] | None = None, cache: bool | str | Path = False,
             **cover_options) -> SphereFit:
    """Body spheres for a URDF (text): the links that ``config.fit`` selects are fitted
    (:func:`fit_links`), the others keep the primitive covers of :meth:`tgo.BodySpheres.from_urdf`
    (``cover_options``: ``spacing``, ``box_cells``, ``mesh_pitch``). Links that no joint moves
    (:func:`static_links`, e.g. the base) get no spheres: they are not part of the moving body
    (:class:`tgo.Robot` would drop their spheres) and use none of the budget. The last few fits
    are kept: the same text, folders and settings give the same fit, computed once. With ``cache``
    (True: the user's cache folder; or a folder) fits are also kept on disk, across runs
    (:mod:`tgo.robot.spheres.fit_cache`: keyed by the URDF, its meshes' content, the settings and
    the fitting code)."""
    cfg = config or SphereFitConfig()
    folders = package_dirs.items() if isinstance(package_dirs, Mapping) else (package_dirs or ())
    key = (urdf, str(base_dir), tuple(sorted(str(f) for f in folders)), cfg,
           None if links is None else tuple(links), tuple(sorted(cover_options.items())))
    if key not in _FIT_CACHE:
        while len(_FIT_CACHE) >= _FIT_CACHE_SIZE:
            _FIT_CACHE.pop(next(iter(_FIT_CACHE)))
        def compute() -> SphereFit:
            return _fit_urdf(urdf, base_dir, package_dirs, cfg, links, cover_options)

        disk = cache_key(urdf, base_dir, package_dirs, cfg, links, cover_options) if cache else None
        _FIT_CACHE[key] = compute() if disk is None else cached_fit(
            cache_folder(None if cache is True else cache), disk, cfg, compute)
    return _FIT_CACHE[key]


def forget_fits() -> None:
    """Drop the fits kept in memory (those on disk stay)."""
    _FIT_CACHE.clear()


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
        others = BodySpheres.from_urdf(urdf, links=rest, base_dir=base_dir, package_dirs=package_dirs, **cover_options)
    if not chosen and not rest:
        on_static = sorted({sh.link for sh in collision_shapes(urdf)} & static)
        if on_static:
            raise ValueError(f"body spheres: every collision shape is on a link that no joint moves ({on_static})")
        raise ValueError("body spheres: the URDF has no collision shapes" + (f" on links {list(links)}" if links else ""))
    return SphereFit(fit.links, others, cfg)
