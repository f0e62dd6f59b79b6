"""The blueprint of a recording: the layout the Rerun viewer opens it with, and reading it back.

:func:`scene_view` frames the task-space data (a 2-D view for P = 2, else a 3-D one with an
eye at the front right, above), :func:`make_blueprint` puts it at three quarters of the width
beside the cost plots and sets the time panel's timeline; :class:`tgo.viz.recording.Recording`
sends the result with its data. :func:`read_blueprint` reads the stored layout of an ``.rrd``
file back (its blueprint store, through ``rerun.chunk.RrdReader``).

Example::

    import numpy as np
    from tgo.viz.blueprint import make_blueprint, read_blueprint, scene_view
    from tgo.viz.recording import Recording

    scene = scene_view(2, np.zeros(2), np.ones(2), ["timeline iteration: the plans per iteration"])
    layout = make_blueprint(scene, {"tgo cost per iteration": ["costs/tgo/smooth"]}, "iteration")
    with Recording("layout.rrd") as rec:
        rec.log_costs("tgo", {"smooth": np.linspace(2.0, 1.0, 5)})
        rec.send_blueprint(layout)                              # instead of the one close() sends
    [v["area"] for v in read_blueprint("layout.rrd")["views"]]  # [0.75, 0.25]
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import rerun.blueprint as rrb

__all__ = ["scene_view", "make_blueprint", "read_blueprint"]

# 3-D eye: from the front right, above, at this many scene diagonals from the scene's centre
_EYE_DIRECTION = np.array([1.0, -0.8, 0.6])
_EYE_DISTANCE = 0.9
_SCENE_SHARE = 3.0  # the scene view's column share against 1 for the plots


def scene_view(dims: int | None, lo: np.ndarray | None, hi: np.ndarray | None, notes: Sequence[str]) -> rrb.View:
    """The view of ``world``, framed on the data's bounds ``lo``, ``hi`` (P,) (None: the unit box),
    for P = ``dims``; ``notes`` (what the timelines show) are added to its name."""
    name = "scene" + (" · " + " · ".join(notes) if notes else "")
    lo = lo if lo is not None else np.zeros(dims or 3)
    hi = hi if hi is not None else np.ones(dims or 3)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    if dims == 2:
        pad = 0.05 * size
        bounds = rrb.VisualBounds2D(x_range=[lo[0] - pad, hi[0] + pad], y_range=[-hi[1] - pad, -lo[1] + pad])
        return rrb.Spatial2DView(origin="/", contents=["world/**"], name=name, visual_bounds=bounds)
    center = 0.5 * (lo + hi)
    eye = center + _EYE_DISTANCE * size * _EYE_DIRECTION / np.linalg.norm(_EYE_DIRECTION)
    return rrb.Spatial3DView(origin="world", contents=["$origin/**"], name=name,
                             eye_controls=rrb.EyeControls3D(position=eye, look_target=center, eye_up=[0, 0, 1]))


def make_blueprint(scene: rrb.View, plots: Mapping[str, Sequence[str]], timeline: str | None) -> rrb.Blueprint:
    """``scene`` at three quarters of the width, one time-series plot per entry of ``plots``
    (title -> entities) stacked on the right, the time panel on ``timeline``, the blueprint and
    selection panels collapsed."""
    views = [rrb.TimeSeriesView(origin="/", contents=ents, name=title) for title, ents in plots.items()]
    layout = rrb.Horizontal(scene, rrb.Vertical(*views), column_shares=[_SCENE_SHARE, 1.0]) if views else scene
    return rrb.Blueprint(
        layout,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline=timeline),
        auto_views=False,
    )


_CONTAINER_KINDS = {1: "tabs", 2: "horizontal", 3: "vertical", 4: "grid"}


def read_blueprint(path: str | Path) -> dict[str, Any]:
    """The blueprint stored in an ``.rrd`` file (its blueprint store, read with ``RrdReader``).

    Returns ``{"application_id", "timeline": the time panel's timeline (or None), "views":
    [{"kind": "2D" | "3D" | "TimeSeries" | ..., "name", "origin", "contents": [queries],
    "area": the view's fraction of the viewport from the containers' shares}], in layout
    order}``. Raises ``ValueError`` if the file holds no blueprint.
    """
    import uuid

    from rerun.chunk import RrdReader

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(path)
    reader = RrdReader(path)
    stores = reader.blueprints()
    if not stores:
        raise ValueError(f"{path}: no blueprint in this recording")
    fields: dict[str, dict[str, Any]] = {}  # entity -> component -> last value
    for chunk in reader.stream(store=stores[-1]):
        batch = chunk.to_record_batch()
        ent = fields.setdefault(chunk.entity_path.lstrip("/"), {})
        for name, column in zip(batch.schema.names, batch.columns):
            if ":" in name and len(column):
                ent[name.split(":", 1)[1]] = column[len(column) - 1].as_py()

    def first(values):
        return values[0] if isinstance(values, list) and values else values

    views = []

    def walk(ref: str, area: float) -> None:
        node = fields.get(ref, {})
        if ref.startswith("view/"):
            views.append({
                "kind": first(node.get("class_identifier")),
                "name": first(node.get("display_name")),
                "origin": first(node.get("space_origin")),
                "contents": list(fields.get(f"{ref}/ViewContents", {}).get("query") or []),
                "area": area,
            })
            return
        children = list(node.get("contents") or [])
        kind = _CONTAINER_KINDS.get(first(node.get("container_kind")), "grid")
        shares = node.get("col_shares") if kind == "horizontal" else node.get("row_shares") if kind == "vertical" else None
        if not shares or len(shares) != len(children):
            shares = [1.0] * len(children)
        total = float(sum(shares)) or 1.0
        for child, share in zip(children, shares):
            walk(child, area * (1.0 if kind == "tabs" else share / total))

    root = first(fields.get("viewport", {}).get("root_container"))
    if root is not None:
        walk(f"container/{uuid.UUID(bytes=bytes(root))}", 1.0)
    return {
        "application_id": stores[-1].application_id,
        "timeline": first(fields.get("time_panel", {}).get("timeline")),
        "views": views,
    }
