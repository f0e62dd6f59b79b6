"""A Rerun recording stream whose only sink is an ``.rrd`` file, for task-space data of dimension P.

:class:`TaskSpaceStream` wraps one :class:`rerun.RecordingStream` saved to a file
(``RecordingStream.save(path)``, the file sink of rerun-sdk 0.41): nothing here spawns a viewer
or opens a network connection. The first task-space input fixes P: P = 2 data are drawn with
2-D archetypes (``Points2D``, ``LineStrips2D``) in the draw order of :data:`tgo.viz.drawing._ORDER_2D`,
P = 3 data with 3-D ones, and mixing the two raises ``ValueError``. The stream keeps what the
blueprint needs (the bounds of the data, the cost plots, the timelines used) and sends the
blueprint (:mod:`tgo.viz.blueprint`) on :meth:`TaskSpaceStream.close`.
:class:`tgo.viz.recording.Recording` builds tgo's entities on it.

A stream with one entity of its own, as :class:`tgo.viz.recording.Recording` has all of tgo's.
Example::

    import numpy as np
    from tgo.viz.rerun_stream import TaskSpaceStream

    class Landmarks(TaskSpaceStream):
        def log_landmarks(self, points):                                 # (K, P)
            p = self._task(points, "points", 2, "(K, P)")                # fixes or checks P
            self._extend(p)                                              # frames the scene view
            self._rec().log("world/landmarks", self._points(p, (40, 170, 60, 255), 0.01, "path"), static=True)

    with Landmarks("landmarks.rrd") as out:
        out.log_landmarks(np.random.rand(20, 2))
    out.dims                                                             # 2
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType
from typing import Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from tgo.viz.blueprint import make_blueprint, scene_view
from tgo.viz.drawing import ORDER_2D, PALETTE, PLAN_COLORS, ArrayLike, check_ndim, as_numpy

__all__ = ["TaskSpaceStream"]


class TaskSpaceStream:
    """A Rerun recording written to ``path`` (an ``.rrd`` file) only; see the module docstring.

    Parameters
    ----------
    path:
        Output ``.rrd`` file (parent directories are created).
    application_id:
        Rerun application id (recordings are grouped by it in the viewer; the blueprint belongs to it).
    recording_name:
        Optional human-readable recording name (a recording property).
    line_radius:
        Default radius (m) of line strips; point radii default to twice this.
    dims:
        P, the task-space dimension (2 or 3); default: that of the first task-space input.
    """

    def __init__(
        self,
        path: str | Path,
        application_id: str = "tgo",
        recording_name: str | None = None,
        *,
        line_radius: float = 0.004,
        dims: int | None = None,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.line_radius = float(line_radius)
        self._plan_colors: dict[str, tuple[int, ...]] = {}
        # default_enabled=True: written even if the global rerun default is "off"; the
        # RERUN=off environment variable still disables logging (save() then warns).
        self.stream = rr.RecordingStream(application_id, default_enabled=True)
        self.stream.save(self.path)  # file sink only: no viewer, no gRPC
        self._closed = False
        self._blueprint_sent = False
        self.dims: int | None = None
        self._lo: np.ndarray | None = None  # (P,) bounds of the world data
        self._hi: np.ndarray | None = None
        self._plots: dict[str, list[str]] = {}  # plot title -> cost entities
        self._notes: list[str] = []  # what further timelines show, for the scene view's title
        self._last_iteration: int | None = None
        self._plans_per_iteration = False
        self._waypoints = False
        if recording_name is not None:
            self.stream.send_recording_name(recording_name)
        if dims is not None:
            self._set_dims(int(dims))

    # ------------------------------------------------------------------ lifecycle
    def __enter__(self) -> "TaskSpaceStream":
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc_val: BaseException | None,
        exc_tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Send the blueprint (unless :meth:`send_blueprint` did), flush and disconnect the
        file sink (writes the RRD footer). Idempotent."""
        if self._closed:
            return
        if not self._blueprint_sent:
            self.send_blueprint()
        self._closed = True
        self.stream.flush()
        self.stream.disconnect()

    @property
    def closed(self) -> bool:
        return self._closed

    def _rec(self) -> rr.RecordingStream:
        if self._closed:
            raise RuntimeError(f"Recording {self.path} is closed")
        return self.stream

    def plan_color(self, name: str) -> tuple[int, ...]:
        """Default color of a plan/arm named ``name`` (tgo red, chomp blue, initial magenta, ...)."""
        key = name.lower()
        if key in PLAN_COLORS:
            return PLAN_COLORS[key]
        if key not in self._plan_colors:
            self._plan_colors[key] = PALETTE[len(self._plan_colors) % len(PALETTE)]
        return self._plan_colors[key]

    # ------------------------------------------------------------------ task space
    def _set_dims(self, P: int) -> None:
        if P not in (2, 3):
            raise ValueError(f"dims: expected P = 2 or 3, got {P}")
        self.dims = P
        if P == 3:
            view = rr.ViewCoordinates.RIGHT_HAND_Z_UP
        else:  # 2-D views draw y downwards: mirror it so that y points up on screen
            view = rr.Transform3D(mat3x3=np.diag([1.0, -1.0, 1.0]))
        self._rec().log("world", view, static=True)

    def _task(self, x: ArrayLike, name: str, ndim: int | None = None, layout: str = "") -> np.ndarray:
        """``x`` as float64 with last axis P (fixing the recording's P on first use)."""
        a = as_numpy(x)
        if a.ndim == 0 or a.shape[-1] not in (2, 3):
            raise ValueError(f"{name}: last axis must be P = 2 or 3, got shape {a.shape}")
        if self.dims is None:
            self._set_dims(a.shape[-1])
        elif a.shape[-1] != self.dims:
            raise ValueError(f"{name}: this recording has P = {self.dims} task axes, got shape {a.shape}")
        if ndim is not None:
            check_ndim(a, ndim, name, layout)
        return a

    def _extend(self, points: np.ndarray, radii: np.ndarray | float = 0.0) -> None:
        """Grow the bounds of the world data by ``points`` (..., P) with ``radii`` (...,)."""
        flat = points.reshape(-1, points.shape[-1])
        r = np.broadcast_to(np.asarray(radii, dtype=np.float64), points.shape[:-1]).reshape(-1, 1)
        ok = np.isfinite(flat).all(1)
        if not ok.any():
            return
        lo, hi = (flat[ok] - r[ok]).min(0), (flat[ok] + r[ok]).max(0)
        self._lo = lo if self._lo is None else np.minimum(self._lo, lo)
        self._hi = hi if self._hi is None else np.maximum(self._hi, hi)

    def _strips(self, strips, color, radius: float, layer: str, labels=None):
        """Line strips (each (n, P)) of this recording's dimension."""
        if self.dims == 2:
            return rr.LineStrips2D(strips, colors=[color], radii=[radius], labels=labels, draw_order=ORDER_2D[layer])
        return rr.LineStrips3D(strips, colors=[color], radii=[radius], labels=labels)

    def _points(self, points: np.ndarray, color, radii, layer: str):
        if self.dims == 2:
            return rr.Points2D(points, colors=[color], radii=radii, draw_order=ORDER_2D[layer])
        return rr.Points3D(points, colors=[color], radii=radii)

    def _spheres(self, centers: np.ndarray, radii: np.ndarray, color):
        """Spheres as points with radii in metres: shaded spheres in 3-D (``Points3D``, far
        cheaper to draw than ellipsoid meshes), discs in 2-D (``Points2D``)."""
        if self.dims == 2:
            return rr.Points2D(centers, radii=radii, colors=[color], draw_order=ORDER_2D["obstacle"])
        return rr.Points3D(centers, radii=radii, colors=[color])

    # ------------------------------------------------------------------ timelines
    def _note_iteration(self, last: int) -> None:
        self._last_iteration = last if self._last_iteration is None else max(self._last_iteration, last)

    def _send_waypoints(self, entity: str, archetype, style: dict, layer: str | None, columns, N: int,
                        iteration: int | None) -> None:
        """One row per waypoint of ``columns`` (partitioned into N rows) on timeline ``waypoint``
        (and at ``iteration`` on ``iteration``), with the ``style`` components logged once, statically."""
        if self.dims == 2 and layer is not None:
            style = {**style, "draw_order": ORDER_2D[layer]}
        rec = self._rec()
        rec.log(entity, archetype.from_fields(**style), static=True)
        indexes = [rr.TimeColumn("waypoint", sequence=np.arange(N))]
        if iteration is not None:
            indexes.append(rr.TimeColumn("iteration", sequence=np.full(N, iteration)))
        rec.send_columns(entity, indexes=indexes, columns=columns)
        self._waypoints = True

    # ------------------------------------------------------------------ blueprint
    def blueprint(self) -> rrb.Blueprint:
        """The layout the recording opens with (:func:`tgo.viz.blueprint.make_blueprint`): the scene
        view (2-D for P = 2, 3-D with an eye at the front right, above) at three quarters of the
        width, the cost plots stacked on the right (one per entry of ``plot`` in
        :meth:`tgo.viz.recording.Recording.log_costs`), the time panel on ``iteration`` (else
        ``waypoint``), the blueprint and selection panels collapsed. The scene view's title names
        each timeline the recording has and what it shows."""
        notes = []
        if self._plans_per_iteration:
            notes.append("timeline iteration: the plans per iteration")
        elif self._last_iteration is not None:  # no plan history: the costs alone are on it
            notes.append("timeline iteration: the cost curves")
        if self._waypoints:
            notes.append("timeline waypoint: the arm along the final plan")
        notes += self._notes
        timeline = "iteration" if self._last_iteration is not None else "waypoint" if self._waypoints else None
        return make_blueprint(scene_view(self.dims, self._lo, self._hi, notes), self._plots, timeline)

    def add_plots(self, plots: Mapping[str, Sequence[str]], note: str | None = None) -> None:
        """Add time-series plots (title -> entities) to :meth:`blueprint`, and a ``note`` on what a
        timeline shows to the scene view's title."""
        for title, entities in plots.items():
            self._plots.setdefault(title, []).extend(entities)
        if note is not None and note not in self._notes:
            self._notes.append(note)

    def send_blueprint(self, blueprint: rrb.BlueprintLike | None = None) -> None:
        """Send ``blueprint`` (default :meth:`blueprint`) as the recording's active and default one."""
        self._rec().send_blueprint(blueprint if blueprint is not None else self.blueprint())
        self._blueprint_sent = True
