"""Time bases of demonstrations: samples at uneven times put on a uniform grid, and the exact DTW
warping path that :meth:`tgo.Demonstrations.align` follows.

Example::

    import numpy as np
    from tgo.demos.time_alignment import uniform_in_time
    t = np.array([0.0, 0.1, 0.4, 1.0])
    q = np.stack([t, 2 * t], 1)                   # (T, D) samples at times t
    uniform_in_time(t, q)                         # (T, D) at 0, 1/3, 2/3, 1
"""

from __future__ import annotations

import numpy as np

__all__ = ["uniform_in_time", "warping_path"]


def uniform_in_time(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Samples ``q`` (T, D) taken at strictly increasing times ``t`` (T,), linearly interpolated onto T
    uniformly spaced times from ``t[0]`` to ``t[-1]`` (end points kept exactly)."""
    grid = np.linspace(t[0], t[-1], len(t))  # (T,)
    return np.stack([np.interp(grid, t, q[:, j]) for j in range(q.shape[1])], 1)  # (T, D)


def warping_path(dtw_ndim, a: np.ndarray, b: np.ndarray):
    """dtaidistance's exact DTW path, by its C library when present (same path as pure Python)."""
    try:
        from dtaidistance import dtw_cc  # noqa: F401  (compiled extension of the wheel)
    except ImportError:
        return dtw_ndim.warping_path(a, b)
    if a.shape[1] == 1:  # dtaidistance's C n-dim path rejects D = 1
        return dtw_ndim.warping_path(a, b)
    # the C path takes writable float64 buffers; the demos' arrays are read-only
    return dtw_ndim.warping_path(np.array(a, dtype=np.float64), np.array(b, dtype=np.float64), use_c=True)
