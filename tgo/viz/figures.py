"""Matplotlib figures of the paper's experiments (PNG, no display needed).

Example::

    from tgo.viz.figures import plot_planar_scene
    plot_planar_scene("fig2_late.png", demos_ee, mean, cov, centers, radii,
                      paths={"tgo": ee_tgo, "chomp": ee_chomp}, arms={"tgo": skeleton_tgo})
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Ellipse  # noqa: E402

__all__ = [
    "COLORS", "plot_planar_scene", "plot_planar_panels", "plot_deviation_profiles", "plot_fig3", "plot_fig8", "plot_convergence",
]

COLORS = {"tgo": "tab:red", "chomp": "tab:blue", "initial": "m", "demos": "0.65", "mean": "k", "expert": "tab:green"}


def as_numpy(x) -> np.ndarray:
    return x.detach().cpu().numpy() if hasattr(x, "detach") else np.asarray(x)


def _covariance_ellipse(mean, cov, n_sigma=1.0, **kw) -> Ellipse:
    vals, vecs = np.linalg.eigh(cov)
    angle = np.degrees(np.arctan2(vecs[1, -1], vecs[0, -1]))
    w, h = 2 * n_sigma * np.sqrt(np.maximum(vals[::-1], 0))
    return Ellipse(mean, w, h, angle=angle, **kw)


def _save(fig, path: str | Path) -> Path:
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def plot_planar_scene(
    path: str | Path,
    demos_ee,
    mean,
    cov,
    centers,
    radii,
    paths: Mapping[str, np.ndarray],
    arms: Mapping[str, np.ndarray] | None = None,
    title: str = "",
    every: int = 3,
) -> Path:
    """Fig. 2-style plot: demonstrations, the mean with 1σ ellipses, obstacles, arm poses and
    each planner's end-effector path. ``arms[name]`` is (N, L, 2) skeleton points."""
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    _draw_planar_scene(ax, demos_ee, mean, cov, centers, radii, paths, arms, title, every)
    return _save(fig, path)


def plot_planar_panels(path: str | Path, panels: Sequence[Mapping], columns: int = 3) -> Path:
    """Several Fig. 2-style scenes side by side; each panel is the keyword arguments of
    :func:`plot_planar_scene` without ``path``."""
    rows = -(-len(panels) // columns)
    fig, axes = plt.subplots(rows, columns, figsize=(3.4 * columns, 3.2 * rows), squeeze=False)
    for k, (ax, panel) in enumerate(zip(axes.flat, panels)):
        _draw_planar_scene(ax, **panel)
        ax.title.set_fontsize(8)
        if k:  # one legend for all panels
            ax.get_legend().remove()
    for ax in axes.flat[len(panels):]:
        ax.set_axis_off()
    return _save(fig, path)


def _draw_planar_scene(ax, demos_ee, mean, cov, centers, radii, paths, arms=None, title="", every=3) -> None:
    demos_ee, mean, cov = as_numpy(demos_ee), as_numpy(mean), as_numpy(cov)
    for d in demos_ee:
        ax.plot(d[:, 0], d[:, 1], color=COLORS["demos"], lw=0.8, zorder=1)
    for t in range(0, len(mean), every):
        ax.add_patch(_covariance_ellipse(mean[t], cov[t], fc="0.5", ec="none", alpha=0.18, zorder=0))
    for c, r in zip(as_numpy(centers), as_numpy(radii)):
        ax.add_patch(Circle(c, r, color="k", zorder=3))
    for name, sk in (arms or {}).items():
        sk = as_numpy(sk)
        for t in np.linspace(0, len(sk) - 1, 7).round().astype(int):
            ax.plot(sk[t, :, 0], sk[t, :, 1], "-o", color=COLORS.get(name, "k"), lw=1.0, ms=2.5, alpha=0.35, zorder=2)
    ax.plot(mean[:, 0], mean[:, 1], "--", color=COLORS["mean"], lw=1.2, label="demo mean (initial)", zorder=4)
    for name, p in paths.items():
        p = as_numpy(p)
        ax.plot(p[:, 0], p[:, 1], "-", color=COLORS.get(name, None), lw=2.0, label=name, zorder=5)
    ax.plot(*mean[0], "ks", ms=6, zorder=6)
    ax.plot(*mean[-1], "k*", ms=10, zorder=6)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)


def plot_deviation_profiles(path: str | Path, profiles: Mapping[str, np.ndarray], sigma: np.ndarray, title: str = "") -> Path:
    """Per-waypoint EE deviation of each planner, with the demos' σ_e^max(t) on a twin axis."""
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    for name, prof in profiles.items():
        prof = as_numpy(prof)
        phase = np.linspace(0, 1, prof.shape[-1])
        ax.plot(phase, prof, color=COLORS.get(name, None), lw=1.8, label=name)
    ax.set_xlabel("phase")
    ax.set_ylabel("‖x_e − E[x_e]‖² [m²]")
    ax2 = ax.twinx()
    sigma = as_numpy(sigma)
    ax2.fill_between(np.linspace(0, 1, len(sigma)), 0, sigma, color="0.5", alpha=0.2, label="demo σ")
    ax2.set_ylabel("demo σ_e^max [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title)
    return _save(fig, path)


def plot_fig3(path: str | Path, smoothness: Mapping[str, np.ndarray], deviation: Mapping[str, np.ndarray]) -> Path:
    """Fig. 3-style box plots over random trials: (a) smoothness Σ‖q̈‖², (b) deviation Σ‖x_e − E[x_e]‖²."""
    names = list(smoothness)
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.6))
    for ax, data, label in ((axes[0], smoothness, "(a) smoothness Σ‖q̈‖²"), (axes[1], deviation, "(b) deviation Σ‖x_e − E[x_e]‖² [m²]")):
        box = ax.boxplot([as_numpy(data[n]) for n in names], patch_artist=True, widths=0.5)
        ax.set_xticks(range(1, len(names) + 1), names)
        for patch, n in zip(box["boxes"], names):
            patch.set_facecolor(COLORS.get(n, "0.7"))
            patch.set_alpha(0.5)
        ax.set_title(label, fontsize=10)
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


def plot_fig8(path: str | Path, paths: dict, can: np.ndarray, obstacles: np.ndarray, context, title: str = "",
              max_points: int = 4000) -> Path:
    """Fig. 8-like figure: TCP paths (tgo red, CHOMP blue, initial prediction magenta) with the
    obstacle (green) and can (orange) point clouds, in a 3-D view and a top view."""
    rng = np.random.default_rng(0)

    def thin(p):
        return p if len(p) <= max_points else p[rng.choice(len(p), max_points, replace=False)]

    obs, cn = thin(obstacles), thin(can)
    fig = plt.figure(figsize=(11, 5))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if len(obs):
        ax.scatter(obs[:, 0], obs[:, 1], obs[:, 2], s=1, c="tab:green", alpha=0.35, label="obstacles")
    ax.scatter(cn[:, 0], cn[:, 1], cn[:, 2], s=1, c="tab:orange", alpha=0.5, label="can")
    for name, p in paths.items():
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=COLORS.get(name), lw=2 if name != "initial" else 1.5,
                ls="-" if name != "initial" else "--", label=name)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.view_init(elev=28, azim=-130)
    allp = np.concatenate([*paths.values(), cn], 0)
    mid = 0.5 * (allp.min(0) + allp.max(0))
    half = 0.5 * float((allp.max(0) - allp.min(0)).max())
    ax.set_xlim(mid[0] - half, mid[0] + half), ax.set_ylim(mid[1] - half, mid[1] + half), ax.set_zlim(0, 2 * half)
    ax.set_title("(a) 3-D view")
    ax.legend(loc="upper left", fontsize=7)
    ax2 = fig.add_subplot(1, 2, 2)
    if len(obs):
        ax2.scatter(obs[:, 0], obs[:, 1], s=1, c="tab:green", alpha=0.3)
    ax2.scatter(cn[:, 0], cn[:, 1], s=1, c="tab:orange", alpha=0.5)
    for name, p in paths.items():
        ax2.plot(p[:, 0], p[:, 1], color=COLORS.get(name), lw=2 if name != "initial" else 1.5,
                 ls="-" if name != "initial" else "--", label=name)
    ax2.plot(*np.asarray(context)[:2], "k+", ms=10, label="can axis")
    ax2.set_aspect("equal")
    ax2.set_xlabel("x [m]"), ax2.set_ylabel("y [m]")
    ax2.set_title("(b) top view")
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def plot_convergence(path: str | Path, histories: Mapping[str, np.ndarray], ylabel: str = "cost", reference: Mapping[str, float] | None = None, log: bool = True, xlabel: str = "iteration") -> Path:
    """Curves (one per name) against iteration or generation, with optional horizontal references."""
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    for name, h in histories.items():
        ax.plot(as_numpy(h), label=name, lw=1.6)
    for name, v in (reference or {}).items():
        ax.axhline(v, ls="--", color="k", lw=1.0, label=name)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)
