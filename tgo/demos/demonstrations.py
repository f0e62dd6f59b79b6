"""Demonstrated joint trajectories: validation, DTW time alignment, resampling, ``.npz`` I/O.

A :class:`Demonstrations` holds M joint trajectories ``(T_i, D)`` (lengths may differ) and
optional task contexts ``(M, S)`` (e.g. a target position per demonstration). Before a
:class:`tgo.demos.distribution.TrajectoryDistribution` is fitted the demonstrations are synchronised
in time with multivariate dynamic time warping against a reference demonstration
(Osa et al. 2017, Sec. III-A) and resampled to the optimizer's N time steps.

Example::

    import numpy as np
    from tgo.demos.demonstrations import Demonstrations

    trajs = [np.random.rand(120, 3), np.random.rand(150, 3), np.random.rand(90, 3)]
    demos = Demonstrations(trajs, contexts=np.random.rand(3, 2), metadata={"task": "reach"})
    demos.check_dof(3, robot="planar3")
    aligned = demos.align()            # every demo on the median-length demo's time axis
    q = aligned.resample(64).as_tensor()   # (M, N, D) = (3, 64, 3), float64
    aligned.save("demos.npz")
    same = Demonstrations.load("demos.npz")
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from tgo.demos.time_alignment import warping_path

__all__ = ["Demonstrations"]

FORMAT_VERSION = 1
_META_KEY = "meta"  # int64 [format_version, M, D, has_contexts]
_NAMES_KEY = "names"  # unicode (M,)
_METADATA_KEY = "metadata_json"  # unicode 0-d, JSON object
CONTEXTS_KEY = "contexts"  # float64 (M, S)


def _traj_key(i: int) -> str:
    return f"traj_{i:03d}"


def _to_numpy(x: Any, what: str) -> np.ndarray:
    """Convert array-likes and tensors (any device) to a float64 numpy array."""
    if isinstance(x, torch.Tensor):
        x = x.detach().to("cpu", torch.float64).numpy()
    try:
        return np.array(x, dtype=np.float64)  # always a copy: the caller may mutate its input
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{what}: expected a numeric array, got {type(x).__name__} ({exc})") from exc


def _first_nonfinite(a: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.argwhere(~np.isfinite(a))[0])


def _finite_read_only(a: np.ndarray, what: str, where: str) -> np.ndarray:
    """The 2-D array ``a``, made read-only; a ValueError names its first non-finite entry (row r,
    column c) as ``where.format(r, c)``."""
    if not np.isfinite(a).all():
        r, c = _first_nonfinite(a)
        raise ValueError(f"{what}: expected finite values, got {a[r, c]} {where.format(r, c)}")
    a.setflags(write=False)
    return a


def _check_metadata(value: Any, where: str) -> None:
    """Metadata values: str, bool, int, finite float, or (nested) lists of those."""
    if isinstance(value, (str, bool, int)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"demonstrations: metadata {where}: expected a finite number, got {value}")
        return
    if isinstance(value, (list, tuple)):
        for j, v in enumerate(value):
            _check_metadata(v, f"{where}[{j}]")
        return
    raise ValueError(
        f"demonstrations: metadata {where}: expected float, int, str or a list of those, "
        f"got {type(value).__name__}"
    )



def read_npz(path: str | Path, what: str) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file, read without pickle; ValueError naming ``what`` if the file is
    missing or unreadable (not a zip, object arrays that need pickle, truncated, ...)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{what}: file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except Exception as exc:
        raise ValueError(f"{what}: could not read {path} as a pickle-free .npz: {exc}") from exc

class Demonstrations:
    """M demonstrated joint trajectories ``(T_i, D)`` with optional contexts ``(M, S)``.

    Args:
        trajectories: M >= 2 array-likes (numpy, lists or tensors), each ``(T_i, D)`` with
            T_i >= 2 and the same D; stored as float64 numpy copies.
        contexts: optional ``(M, S)`` context vectors, one per demonstration.
        names: optional M names (default ``demo_000``, ``demo_001``, ...).
        metadata: optional ``dict[str, float | int | str | list]``, round-tripped by
            :meth:`save` / :meth:`load` as JSON.

    Instances are immutable in spirit: :meth:`align` and :meth:`resample` return new objects.
    """

    def __init__(
        self,
        trajectories: Sequence[Any],
        contexts: Any | None = None,
        names: Sequence[str] | None = None,
        metadata: dict[str, Any] | None = None,
    ):
        if isinstance(trajectories, (np.ndarray, torch.Tensor)):
            if trajectories.ndim != 3:
                raise ValueError(
                    "demonstrations: expected a sequence of (T, D) arrays or one (M, T, D) array, "
                    f"got an array of shape {tuple(trajectories.shape)}"
                )
            trajectories = list(trajectories)  # (M, T, D) -> M arrays (T, D)
        if isinstance(trajectories, (str, bytes)) or not isinstance(trajectories, Sequence):
            raise ValueError(
                f"demonstrations: expected a sequence of (T, D) arrays, got {type(trajectories).__name__}"
            )
        M = len(trajectories)
        if M < 2:
            raise ValueError(f"demonstrations: expected at least 2 demonstrations, got {M}")

        trajs: list[np.ndarray] = []
        dof: int | None = None
        for i, t in enumerate(trajectories):
            a = _to_numpy(t, f"demonstrations: demo {i}")
            if a.ndim != 2:
                raise ValueError(f"demonstrations: demo {i}: expected a 2-D array (T, D), got shape {a.shape}")
            if dof is None:
                dof = a.shape[1]
                if dof < 1:
                    raise ValueError(f"demonstrations: demo {i}: expected (T, D) with D >= 1, got {a.shape}")
            elif a.shape[1] != dof:
                raise ValueError(f"demonstrations: demo {i}: expected (T, D) with D={dof}, got {a.shape}")
            if a.shape[0] < 2:
                raise ValueError(f"demonstrations: demo {i}: expected at least T=2 samples, got shape {a.shape}")
            trajs.append(_finite_read_only(a, f"demonstrations: demo {i}", "at sample {0} (joint {1})"))
        self._trajs = trajs
        self._dof = int(dof)

        if contexts is None:
            self._contexts = None
        else:
            c = _to_numpy(contexts, "demonstrations: contexts")
            if c.ndim != 2 or c.shape[0] != M or c.shape[1] < 1:
                raise ValueError(f"demonstrations: contexts: expected (M, S) with M={M}, S >= 1, got {c.shape}")
            self._contexts = _finite_read_only(c, "demonstrations: contexts", "for demo {0} (entry {1})")

        if names is None:
            self._names = tuple(f"demo_{i:03d}" for i in range(M))
        else:
            names = [str(n) for n in names] if not isinstance(names, str) else [names]
            if len(names) != M:
                raise ValueError(f"demonstrations: names: expected {M} names, got {len(names)}")
            self._names = tuple(names)

        metadata = {} if metadata is None else metadata
        if not isinstance(metadata, dict):
            raise ValueError(f"demonstrations: metadata: expected a dict, got {type(metadata).__name__}")
        for k, v in metadata.items():
            if not isinstance(k, str):
                raise ValueError(f"demonstrations: metadata: expected str keys, got {k!r}")
            _check_metadata(v, repr(k))
        # Normalise through JSON so that what we hold is exactly what load() gives back.
        self._metadata_json = json.dumps(metadata, sort_keys=True, allow_nan=False)

    # ------------------------------------------------------------------ properties
    @property
    def dof(self) -> int:
        """Number of joints D."""
        return self._dof

    @property
    def num_demos(self) -> int:
        """Number of demonstrations M."""
        return len(self._trajs)

    def __len__(self) -> int:
        return len(self._trajs)

    @property
    def lengths(self) -> tuple[int, ...]:
        """Number of samples T_i of every demonstration."""
        return tuple(t.shape[0] for t in self._trajs)

    @property
    def trajectories(self) -> list[np.ndarray]:
        """The M trajectories, read-only float64 arrays (T_i, D)."""
        return list(self._trajs)

    @property
    def contexts(self) -> np.ndarray | None:
        """Contexts (M, S), read-only float64, or None."""
        return self._contexts

    @property
    def context_dim(self) -> int | None:
        """S, or None without contexts."""
        return None if self._contexts is None else self._contexts.shape[1]

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    @property
    def metadata(self) -> dict[str, Any]:
        """A fresh copy of the metadata dict (lists stay lists)."""
        return json.loads(self._metadata_json)

    def __repr__(self) -> str:
        ctx = "" if self._contexts is None else f", contexts=(M, {self.context_dim})"
        return f"Demonstrations(M={self.num_demos}, D={self.dof}, lengths={list(self.lengths)}{ctx})"

    def check_dof(self, dof: int, robot: str | None = None) -> None:
        """Raise ValueError unless the demonstrations have ``dof`` joints (``robot``: name for the message)."""
        if int(dof) != self._dof:
            who = f" for robot '{robot}'" if robot is not None else ""
            raise ValueError(f"demonstrations: expected D={int(dof)} joints{who}, got {self._dof}")

    def _replace(self, trajectories: list[np.ndarray]) -> "Demonstrations":
        return Demonstrations(trajectories, self._contexts, self._names, json.loads(self._metadata_json))

    # ------------------------------------------------------------------ time alignment
    def _reference_index(self, reference: int | str) -> int:
        M = self.num_demos
        if isinstance(reference, str):
            if reference != "median":
                raise ValueError(f"align: expected reference 'median' or a demo index, got '{reference}'")
            # Lower median of the lengths; among equal lengths the first demo wins.
            order = np.argsort(np.asarray(self.lengths), kind="stable")
            return int(order[(M - 1) // 2])
        if isinstance(reference, (bool, np.bool_)) or not isinstance(reference, (int, np.integer)):
            raise ValueError(f"align: expected reference 'median' or a demo index, got {reference!r}")
        r = int(reference)
        if not -M <= r < M:
            raise ValueError(f"align: expected a reference index in [0, {M}), got {r}")
        return r % M

    def align(self, reference: int | str = "median") -> "Demonstrations":
        """Synchronise all demonstrations in time with exact multivariate DTW (Sec. III-A).

        ``reference`` is a demo index or ``"median"`` (the demo with the median length; lower
        median for even M, first such demo on ties). For every other demo the full, unconstrained
        DTW warping path to the reference is computed with
        :func:`dtaidistance.dtw_ndim.warping_path` (squared Euclidean cost over all D joints, no
        window, no pruning; its C implementation where the installed wheel has it, which gives the
        same path ~300x faster than the pure-Python one). Sample r of the aligned demo is the mean of all samples of the demo
        that the path matches with reference sample r, so every aligned demo has the reference's
        length and the reference itself is returned unchanged. Contexts, names and metadata are kept.
        """
        from dtaidistance import dtw_ndim

        ref_idx = self._reference_index(reference)
        ref = np.ascontiguousarray(self._trajs[ref_idx])  # (T_r, D)
        T_r = ref.shape[0]
        out: list[np.ndarray] = []
        for i, traj in enumerate(self._trajs):
            if i == ref_idx:
                out.append(ref.copy())
                continue
            path = np.asarray(warping_path(dtw_ndim, ref, np.ascontiguousarray(traj)), dtype=np.int64)  # (L, 2)
            r_idx, k_idx = path[:, 0], path[:, 1]
            counts = np.bincount(r_idx, minlength=T_r)  # (T_r,)
            if counts.shape[0] != T_r or (counts == 0).any():  # a DTW path visits every index
                raise RuntimeError(f"align: DTW path for demo {i} does not cover the reference")
            sums = np.zeros((T_r, self._dof))
            np.add.at(sums, r_idx, traj[k_idx])
            out.append(sums / counts[:, None])  # (T_r, D)
        return self._replace(out)

    def smooth(self, sigma: float) -> "Demonstrations":
        """Gaussian low-pass filter along time, ``sigma`` in samples (0 returns a copy).

        DTW re-indexing leaves steps in the aligned demos (a stretch of reference samples mapped
        to one demo sample repeats it), and their second differences dominate a smoothness
        measure Σ‖q̈‖². The filter uses an odd extension about both end points, so the start
        and end samples are kept exactly."""
        if not (isinstance(sigma, (int, float, np.integer, np.floating)) and math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"smooth: expected a finite sigma >= 0 (samples), got {sigma!r}")
        if sigma == 0:
            return self._replace([t.copy() for t in self._trajs])
        half = int(math.ceil(4 * sigma))
        k = np.exp(-0.5 * (np.arange(-half, half + 1) / sigma) ** 2)
        k /= k.sum()
        out = []
        for traj in self._trajs:
            T = traj.shape[0]
            h = min(half, T - 1)
            head = 2 * traj[0] - traj[h:0:-1]  # odd extension: keeps traj[0] under the filter
            tail = 2 * traj[-1] - traj[-2 : -h - 2 : -1]
            ext = np.concatenate([head, traj, tail], 0)  # (T + 2h, D)
            kk = k[half - h : half + h + 1] / k[half - h : half + h + 1].sum()
            filt = np.stack([np.convolve(ext[:, j], kk, mode="valid") for j in range(self._dof)], 1)
            out.append(filt)  # (T, D)
        return self._replace(out)

    def resample(self, N: int) -> "Demonstrations":
        """Linearly interpolate every demo onto N samples uniformly spaced in normalised time [0, 1].

        Demo i's samples sit at ``linspace(0, 1, T_i)``; end points are kept exactly.
        """
        if isinstance(N, (bool, np.bool_)) or not isinstance(N, (int, np.integer)) or N < 2:
            raise ValueError(f"resample: expected an integer N >= 2, got {N!r}")
        t_new = np.linspace(0.0, 1.0, int(N))  # (N,)
        out = []
        for traj in self._trajs:
            t_old = np.linspace(0.0, 1.0, traj.shape[0])  # (T_i,)
            out.append(np.stack([np.interp(t_new, t_old, traj[:, j]) for j in range(self._dof)], axis=1))  # (N, D)
        return self._replace(out)

    # ------------------------------------------------------------------ tensors
    def as_tensor(self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
        """All trajectories as one tensor (M, N, D); requires equal lengths."""
        lengths = set(self.lengths)
        if len(lengths) != 1:
            raise ValueError(
                f"demonstrations: expected equal lengths for a (M, N, D) tensor, got lengths {list(self.lengths)}; "
                "call .align() and/or .resample(N) first"
            )
        return torch.as_tensor(np.stack(self._trajs), dtype=dtype, device=device)  # (M, N, D)

    def contexts_as_tensor(
        self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None
    ) -> torch.Tensor | None:
        """Contexts as a tensor (M, S), or None."""
        if self._contexts is None:
            return None
        return torch.as_tensor(self._contexts.copy(), dtype=dtype, device=device)  # (M, S)

    # ------------------------------------------------------------------ I/O
    def save(self, path: str | Path) -> Path:
        """Write a pickle-free ``.npz`` (``traj_000``, ... , optional ``contexts``, ``meta``,
        ``names``, ``metadata_json``). numpy appends ``.npz`` if missing; the written path is returned."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        arrays: dict[str, np.ndarray] = {
            _META_KEY: np.array(
                [FORMAT_VERSION, self.num_demos, self._dof, int(self._contexts is not None)], dtype=np.int64
            ),
            _NAMES_KEY: np.array(self._names, dtype=np.str_),
            _METADATA_KEY: np.array(self._metadata_json, dtype=np.str_),
        }
        for i, t in enumerate(self._trajs):
            arrays[_traj_key(i)] = t
        if self._contexts is not None:
            arrays[CONTEXTS_KEY] = self._contexts
        np.savez(path, **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> "Demonstrations":
        """Read a file written by :meth:`save` (``allow_pickle=False``); ValueError on malformed files."""
        path = Path(path)
        data = read_npz(path, "demonstrations")

        def need(key: str) -> np.ndarray:
            if key not in data:
                raise ValueError(f"demonstrations: {path}: expected key '{key}', file has {sorted(data)}")
            return data[key]

        meta = need(_META_KEY)
        if meta.shape != (4,) or not np.issubdtype(meta.dtype, np.integer):
            raise ValueError(f"demonstrations: {path}: expected '{_META_KEY}' int array of shape (4,), got "
                             f"{meta.dtype} {meta.shape}")
        version, M, D, has_ctx = (int(v) for v in meta)
        if version != FORMAT_VERSION:
            raise ValueError(f"demonstrations: {path}: expected format version {FORMAT_VERSION}, got {version}")
        trajs = [need(_traj_key(i)) for i in range(M)]
        extra = sorted(k for k in data if k.startswith("traj_") and k not in {_traj_key(i) for i in range(M)})
        if extra:
            raise ValueError(f"demonstrations: {path}: expected {M} trajectories, found extra keys {extra}")
        contexts = need(CONTEXTS_KEY) if has_ctx else None
        names = need(_NAMES_KEY)
        md = need(_METADATA_KEY)
        if md.ndim != 0 or md.dtype.kind != "U":
            raise ValueError(f"demonstrations: {path}: expected '{_METADATA_KEY}' as a 0-d unicode array")
        try:
            metadata = json.loads(str(md))
        except json.JSONDecodeError as exc:
            raise ValueError(f"demonstrations: {path}: '{_METADATA_KEY}' is not valid JSON: {exc}") from exc
        out = cls(trajs, contexts, [str(n) for n in names], metadata)
        out.check_dof(D)
        return out
