"""What a sphere fit is and gives: its settings (:class:`SphereFitConfig`, :class:`FitLinks`), the
spheres of each fitted link with their checks (:class:`LinkFit`) and the whole fit
(:class:`SphereFit`); :mod:`tgo.robot.spheres.fit` computes it, :mod:`tgo.robot.spheres.fit_cache`
keeps it on disk.

Example::

    from tgo.robot.spheres.fit_result import SphereFitConfig
    SphereFitConfig(budget=30).total(links=6)     # 30 spheres over 6 fitted links
"""

from __future__ import annotations

import dataclasses
import enum
import math
from pathlib import Path
from typing import Mapping

import numpy as np

from tgo.core.checked_fields import check_fields, count, number
from tgo.robot.spheres.body_spheres import BodySpheres

__all__ = ["DEFAULT_SPHERE_BUDGET", "FitLinks", "LinkFit", "SphereFit", "SphereFitConfig"]

# Spheres shared among all fitted links unless a budget is given (at least two per link; the links
# use fewer when an extra sphere would shrink no union by more than ``min_gain``).
DEFAULT_SPHERE_BUDGET = 40


class FitLinks(str, enum.Enum):
    """Which links get fitted spheres: ``auto`` those with a mesh or a box among their collision
    shapes (spheres and cylinders alone keep their exact covers), ``all`` every link with
    collision geometry, ``none`` no link (meshes voxelized, boxes gridded, as
    :meth:`tgo.BodySpheres.from_urdf`)."""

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

    budget: int | None = count(None, low=1, optional=True)
    per_link: int | None = count(None, low=1, optional=True)
    max_per_link: int = count(10, low=1)
    tolerance: float = number(0.005, ge=0)
    slack: float = number(0.002, ge=0)
    min_gain: float = number(2e-6, ge=0)
    surface_samples: int = count(3000, low=1)
    interior_samples: int = count(1000, low=1)
    volume_samples: int = count(40000, low=1)
    iterations: int = count(20, low=1)
    seed: int = count(0)
    fit: str = "auto"

    def __post_init__(self):
        check_fields(self, "body spheres")
        if self.slack >= self.tolerance > 0:
            raise ValueError(f"body spheres: expected slack < tolerance, got slack {self.slack} m, tolerance {self.tolerance} m")
        object.__setattr__(self, "fit", FitLinks.resolve(self.fit).value)

    @classmethod
    def from_mapping(cls, options: Mapping | None) -> "SphereFitConfig":
        """From a config block such as ``body_spheres: {budget: 30}``; unknown keys raise."""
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
