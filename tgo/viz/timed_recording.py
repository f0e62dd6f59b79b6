"""A timed plan in a Rerun recording: the arm moving in real time and each joint's velocity against its limit.

:func:`log_timed` logs a :class:`tgo.timing.parameterize.TimedTrajectory` into a
:class:`tgo.viz.recording.Recording` on the duration timeline ``time`` (seconds from the start):
the arm and its end-effector trace on (at most ``max_frames``) evenly spaced samples, and per
joint its velocity at every sample beside the constant ±limit, and the velocity as a fraction
of the limit (all joints in one plot, within ±1). :func:`timed_plots` gives the plots for
:func:`tgo.viz.blueprint.make_blueprint`.

Example::

    from tgo.timing.parameterize import time_parameterize
    from tgo.viz.recording import Recording
    from tgo.viz.timed_recording import log_timed

    timed = time_parameterize(result, robot, rate=100.0)
    with Recording("timed.rrd") as rec:
        rec.log_plan("tgo", robot, result)
        log_timed(rec, "tgo", robot, timed)                 # -> ["world/timed/tgo/path", ...]
    # the blueprint sent on close has the velocity plots (timed_plots) beside the cost plots

Entity layout (``entity_root = "world/timed"``, ``plot_root = "timing"``):

* ``world/timed/{name}/path``            static EE path through the logged frames
* ``world/timed/{name}``                 arm line strip through the link origins, timeline ``time``
* ``world/timed/{name}/joints``          points at the link origins, timeline ``time``
* ``world/timed/{name}/ee_trace``        EE path up to the current frame, timeline ``time``
* ``timing/velocity/{joint}``            ``Scalars`` q̇_j at every sample (rad/s or m/s)
* ``timing/velocity/{joint}_limit``      two series, +v_j and −v_j, at the first and last sample
* ``timing/velocity_fraction/{joint}``   q̇_j / v_j at every sample
* ``timing/velocity_fraction/limit``     two series, +1 and −1

Joint names are escaped for entity paths (``rr.escape_entity_path_part``). The scalar entities
carry no plan name: log a second timed plan under another ``plot_root``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import rerun as rr
import torch

from tgo.timing.parameterize import TimedTrajectory
from tgo.viz.drawing import COLORS, ORDER_2D, PALETTE
from tgo.viz.recording import Recording

__all__ = ["log_timed", "timed_plots", "frame_indices"]

VELOCITY_PLOT = "joint velocities vs limits"
FRACTION_PLOT = "joint velocity / limit"
_LIMIT_ALPHA = 110  # the ±limit lines: the joint's color, faded


def frame_indices(samples: int, max_frames: int) -> np.ndarray:
    """At most ``max_frames`` indices into ``samples`` samples, evenly spaced, first and last included."""
    if max_frames < 2:
        raise ValueError(f"max_frames: expected at least 2 (the first and last sample), got {max_frames}")
    return np.unique(np.round(np.linspace(0, samples - 1, min(samples, max_frames))).astype(np.int64))


def _entity_part(joint: str) -> str:
    return rr.escape_entity_path_part(joint)


def timed_plots(robot, plot_root: str = "timing") -> dict[str, list[str]]:
    """Plot title -> entities of :func:`log_timed`'s scalars, for ``make_blueprint(scene, plots, "time")``:
    the velocities with their ±limits, and the velocities as fractions of the limits."""
    joints = [_entity_part(j) for j in robot.joint_names]
    return {
        VELOCITY_PLOT: [e for j in joints for e in (f"{plot_root}/velocity/{j}", f"{plot_root}/velocity/{j}_limit")],
        FRACTION_PLOT: [f"{plot_root}/velocity_fraction/{j}" for j in joints] + [f"{plot_root}/velocity_fraction/limit"],
    }


def _check(robot, timed: TimedTrajectory) -> None:
    T = timed.time.shape[0]
    for field in ("q", "qd", "qdd"):
        a = getattr(timed, field)
        if a.shape != (T, robot.dof):
            raise ValueError(f"timed.{field}: expected ({T}, {robot.dof}) for robot '{robot.name}', got {a.shape}")
    if tuple(timed.joint_names) != tuple(robot.joint_names):
        raise ValueError(f"timed.joint_names: expected {tuple(robot.joint_names)} of robot '{robot.name}', "
                         f"got {tuple(timed.joint_names)}")


def _send_series(stream: rr.RecordingStream, entity: str, seconds: np.ndarray, values: np.ndarray,
                 names: Sequence[str], colors: Sequence[Sequence[int]], widths: Sequence[float]) -> None:
    """``values`` (T,) or (T, S) as S series on timeline ``time`` at ``seconds`` (T,), styled once, statically."""
    v = values.reshape(values.shape[0], -1)
    stream.log(entity, rr.SeriesLines(names=list(names), colors=list(colors), widths=list(widths)), static=True)
    stream.send_columns(entity, indexes=[rr.TimeColumn("time", duration=seconds)],
                        columns=rr.Scalars.columns(scalars=v.reshape(-1)).partition([v.shape[1]] * v.shape[0]))


def _send_frames(stream: rr.RecordingStream, entity: str, archetype, style: dict, columns, seconds: np.ndarray) -> None:
    """One row per frame of ``columns`` on timeline ``time`` at ``seconds`` (F,), ``style`` logged statically."""
    stream.log(entity, archetype.from_fields(**style), static=True)
    stream.send_columns(entity, indexes=[rr.TimeColumn("time", duration=seconds)], columns=columns)


def log_timed(rec: Recording, name: str, robot, timed: TimedTrajectory, entity_root: str = "world/timed",
              plot_root: str = "timing", max_frames: int = 400) -> list[str]:
    """Log ``timed`` (a timed plan of ``robot``) into ``rec`` on the duration timeline ``time``; see the
    module docstring for the entities. Returns the entity paths logged."""
    _check(robot, timed)
    stream = rec.stream
    seconds = np.asarray(timed.time, dtype=np.float64)  # (T,)
    frames = frame_indices(seconds.shape[0], int(max_frames))
    F = frames.shape[0]
    with torch.no_grad():
        links = robot.skeleton(torch.as_tensor(timed.q[frames], dtype=torch.float64)).cpu().numpy()  # (F, L, P)
    L, P = links.shape[1:]
    entity = f"{entity_root}/{name}"
    out = [rec.log_path(name, links[:, -1], entity=f"{entity}/path")]  # checks P against the recording, frames the view
    color = rec.plan_color(name)
    strips, points = (rr.LineStrips2D, rr.Points2D) if P == 2 else (rr.LineStrips3D, rr.Points3D)

    def style(layer: str, **kw) -> dict:
        return {**kw, "draw_order": ORDER_2D[layer]} if P == 2 else kw

    t = seconds[frames]  # (F,)
    r = rec.line_radius
    _send_frames(stream, entity, strips, style("arm", colors=[color], radii=[1.5 * r]),
                 strips.columns(strips=list(links)).partition([1] * F), t)
    _send_frames(stream, f"{entity}/joints", points, style("joints", colors=[COLORS["mean"]], radii=[3.0 * r]),
                 points.columns(positions=links.reshape(-1, P)).partition([L] * F), t)
    _send_frames(stream, f"{entity}/ee_trace", strips, style("arm", colors=[color], radii=[0.75 * r]),
                 strips.columns(strips=[links[: n + 1, -1] for n in range(F)]).partition([1] * F), t)
    out += [entity, f"{entity}/joints", f"{entity}/ee_trace"]

    vmax = np.asarray(timed.limits.velocity, dtype=np.float64)  # (D,)
    ends = seconds[[0, -1]]
    for j, joint in enumerate(timed.joint_names):
        col = PALETTE[j % len(PALETTE)]
        faded = (*col[:3], _LIMIT_ALPHA)
        part = _entity_part(joint)
        vel, lim, frac = (f"{plot_root}/velocity/{part}", f"{plot_root}/velocity/{part}_limit",
                          f"{plot_root}/velocity_fraction/{part}")
        _send_series(stream, vel, seconds, timed.qd[:, j], [f"{joint} q̇"], [col], [2.0])
        _send_series(stream, lim, ends, np.array([[vmax[j], -vmax[j]]] * 2), [f"{joint} +limit", f"{joint} −limit"],
                     [faded, faded], [1.0, 1.0])
        _send_series(stream, frac, seconds, timed.qd[:, j] / vmax[j], [f"{joint} q̇ / limit"], [col], [2.0])
        out += [vel, lim, frac]
    limit = f"{plot_root}/velocity_fraction/limit"
    _send_series(stream, limit, ends, np.array([[1.0, -1.0]] * 2), ["+limit", "−limit"],
                 [COLORS["mean"], COLORS["mean"]], [1.0, 1.0])
    rec.add_plots(timed_plots(robot, plot_root), note="timeline time: the timed plan, in seconds")
    return out + [limit]
