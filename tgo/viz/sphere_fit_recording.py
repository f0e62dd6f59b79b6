"""A recording of fitted body spheres over the collision meshes they cover (``tgo spheres`` writes it).

Example::

    from tgo.robot.spheres.fit import SphereFitConfig, fit_urdf, link_geometry
    from tgo.viz.sphere_fit_recording import record_fit
    urdf = ('<robot name="r"><link name="base"/>'
            '<link name="arm"><collision><geometry><box size="0.3 0.1 0.1"/></geometry></collision></link>'
            '<joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>')
    fit = fit_urdf(urdf, config=SphereFitConfig(budget=2))
    record_fit(fit, link_geometry(urdf), frames={}, path="spheres.rrd")   # frames: {link: (4, 4) pose}
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import rerun as rr

from tgo.robot.spheres.fit import SphereFit
from tgo.viz.recording import Recording

__all__ = ["record_fit"]


def record_fit(fit: SphereFit, geometry: Mapping[str, Sequence[tuple]], frames: Mapping[str, np.ndarray], path: str | Path) -> Path:
    """An ``.rrd`` of the spheres over the collision meshes: ``world/links/{link}`` carries the
    link's pose ``frames[link]`` (4, 4), with ``/collision`` (the link's meshes, ``Mesh3D``) and
    ``/spheres`` (``Ellipsoids3D``) in the link frame."""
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
