"""The planner's evaluation: its result type, the checks of a cost term's output, and the
evaluation compiled into one graph (``compile: true``).

:meth:`tgo.Planner.evaluate` gives an :class:`Evaluation`; every term's output goes through
:func:`check_term_shapes`, and at the set-up of a plan a user term's values through
:func:`check_term_values`. :func:`compiled_evaluation` is ``Planner.evaluate`` under
``torch.compile``.

Example::

    ev = planner.evaluate(traj, terms, weights, order=2)
    ev.total, ev.values, ev.gradient, ev.curvature      # (B,), (B, T), (B, N, D), (B', b+1, N, D, D)
"""

from __future__ import annotations

import types
from typing import Callable, NamedTuple

import torch
from torch import Tensor

from tgo.linalg.block_banded import BlockBandedCholesky
from tgo.optim.cost_term import TermEvaluation, TrajectoryKinematics

__all__ = ["Evaluation", "EvaluateFn", "check_term_shapes", "check_term_values", "compiled_evaluation", "compiled_or_none"]


class Evaluation(NamedTuple):
    """The weighted cost of a batch: total (B,), unweighted terms (B, T), gradient (B, N, D)
    (rows 0 and N−1 zero; None at order 0) and the Gauss–Newton curvature (B', b+1, N, D, D)
    (order 2; None where no term has one)."""

    total: Tensor
    values: Tensor
    gradient: Tensor | None
    curvature: Tensor | None


# ---------------------------------------------------------------------- the compiled evaluation
_COMPILED: dict = {}  # (device type, *key) -> (kept object, compiled evaluation)
_COMPILE_FAILED: set = set()  # device types where compiling failed: eager from then on

EvaluateFn = Callable[..., Evaluation]  # (owner, traj, terms, weights, order) -> Evaluation


def compiled_evaluation(evaluate: EvaluateFn, key: tuple, keep: object, device: torch.device | str):
    """``evaluate`` (a plain function ``(owner, traj, terms, weights, order) -> Evaluation``, e.g.
    :meth:`tgo.Planner.evaluate`) under ``torch.compile(fullgraph=True)``, shared by every caller of
    the process with the same ``key`` and device type (None after a failed compilation on that
    device type). ``keep`` (the robot whose layout the key names) is held with the compiled
    function, so that the ``id`` in a key is never reused while the entry lives.

    One graph covers the whole evaluation, so there are no host synchronizations inside it and
    no graph breaks (``fullgraph``: a break is an error, not a silent split). The first call
    compiles for its shapes; a second batch size recompiles once with a dynamic batch, which
    then serves every later size (the shrinking batch of running problems, other batches),
    and dynamo's guards recompile for another term set, dtype or evaluation order. Each key
    gets a compiled function of its own (its own code object, so dynamo's per-function state is
    its own): a robot's kinematic layout (frame indices, levels) is read as constants and must
    not turn into symbolic values because another robot used the same function.

    On CPU the C++ code is generated without SIMD (``cpp.simdlen = 1``): the innermost
    dimensions are 2-3 task coordinates or D joints, which vector lanes of 4-8 doubles waste
    (the planar evaluation ran about 2× slower vectorized). On CUDA the graph is captured as a CUDA
    graph (``mode="reduce-overhead"``), and its outputs are copied out, because the next replay
    reuses their memory."""
    kind = torch.device(device).type
    if kind in _COMPILE_FAILED:
        return None
    full_key = (kind, *key)
    if full_key not in _COMPILED:
        code = evaluate.__code__.replace(co_name=f"{evaluate.__name__}_{len(_COMPILED)}")
        fresh = types.FunctionType(code, evaluate.__globals__, code.co_name, evaluate.__defaults__, evaluate.__closure__)
        if kind == "cuda":
            fn = torch.compile(fresh, fullgraph=True, mode="reduce-overhead")

            def run(*args, _fn=fn):
                torch.compiler.cudagraph_mark_step_begin()
                out = _fn(*args)
                return Evaluation(*(None if t is None else t.clone() for t in out))

            _COMPILED[full_key] = (keep, run)
        else:
            options = {"cpp.simdlen": 1} if kind == "cpu" else None
            _COMPILED[full_key] = (keep, torch.compile(fresh, fullgraph=True, options=options))
    return _COMPILED[full_key][1]


def compiled_or_none(evaluate: EvaluateFn, key: tuple, keep: object, owner, traj: Tensor, terms, weights: Tensor,
                     order: int) -> tuple[Evaluation | None, bool]:
    """The compiled evaluation of ``traj`` (see :func:`compiled_evaluation`), or None where it is
    unavailable, and whether the owner's evaluation traces as one graph. Compiling may fail on
    this device type (from then on every caller of the process evaluates eagerly there), or the
    owner's evaluation may not trace as one graph (False: the owner should evaluate eagerly from
    then on). Either failure warns once."""
    fn = compiled_evaluation(evaluate, key, keep, traj.device)
    if fn is None:
        return None, True
    try:
        return fn(owner, traj, terms, weights, order), True
    except torch._dynamo.exc.BackendCompilerFailed as e:  # e.g. no working C++ compiler
        _COMPILE_FAILED.add(traj.device.type)
        _warn_eager(f"compiling failed on {traj.device.type} ({_first_line(e)}); every planner of "
                    "this process plans eagerly there from now on")
        return None, True
    except torch._dynamo.exc.TorchDynamoException as e:  # a graph break, e.g. a user term's host sync
        _warn_eager(f"the evaluation does not trace as one graph ({_first_line(e)})")
        return None, False


def _first_line(error: Exception) -> str:
    text = str(error).strip()
    return f"{type(error).__name__}: {text.splitlines()[0][:300] if text else ''}"


def _warn_eager(reason: str) -> None:
    import warnings

    warnings.warn(f"planner: compile: true fell back to eager evaluation: {reason}", RuntimeWarning, stacklevel=5)


def check_term_shapes(term, ev, order: int, B: int, N: int, D: int, tk: TrajectoryKinematics) -> None:
    """A term's :class:`TermEvaluation` against the shapes the planner expects (no data is read)."""
    name = getattr(term, "name", type(term).__name__)
    if not isinstance(ev, TermEvaluation):
        raise ValueError(f"cost term '{name}': expected evaluate() to return a TermEvaluation, got {type(ev).__name__}")

    def fail(what, expected, got):
        raise ValueError(f"cost term '{name}': expected {what} of shape {expected}, got {got}")

    if not isinstance(ev.cost, Tensor) or tuple(ev.cost.shape) != (B,):
        fail("a cost", (B,), tuple(ev.cost.shape) if isinstance(ev.cost, Tensor) else type(ev.cost).__name__)
    if order >= 1:
        if ev.point_gradient is not None:
            if tk.state is None:
                raise ValueError(f"cost term '{name}': returned a point gradient but needs_kinematics is False")
            expected = tuple(tk.state.positions.shape)
            got = tuple(ev.point_gradient.shape)
            if got[1:] != expected[1:] or got[0] not in (1, B):
                fail("a point gradient", expected, got)
        if ev.joint_gradient is not None and tuple(ev.joint_gradient.shape) != (B, N, D):
            fail("a joint gradient", (B, N, D), tuple(ev.joint_gradient.shape))
    if order >= 2 and ev.curvature is not None:
        got = tuple(ev.curvature.shape)
        if len(got) != 5 or got[2:] != (N, D, D) or got[0] not in (1, B) or got[1] < 1:
            fail("a curvature", f"(B, b+1, {N}, {D}, {D}) with B in (1, {B})", got)


def check_term_values(term, ev: TermEvaluation) -> None:
    """A user term at the initial trajectory: a finite cost and gradients, and a finite
    curvature with symmetric blocks that is positive semidefinite (a Cholesky factorization of
    the curvature over the interior waypoints, shifted by 1e-9 of its largest diagonal entry,
    must succeed). Raises ValueError naming the term."""
    name = term.name
    for what, t in (("cost", ev.cost), ("point gradient", ev.point_gradient), ("joint gradient", ev.joint_gradient)):
        if t is not None and not bool(torch.isfinite(t).all()):
            b = int((~torch.isfinite(t)).flatten(1).any(1).nonzero()[0]) if t.ndim > 1 else int((~torch.isfinite(t)).nonzero()[0])
            raise ValueError(f"cost term '{name}': expected a finite {what} at the initial trajectory, got NaN or inf (problem {b})")
    H = ev.curvature
    if H is None:
        return
    if not bool(torch.isfinite(H).all()):
        raise ValueError(f"cost term '{name}': expected a finite curvature at the initial trajectory, got NaN or inf")
    H = H[:, :, 1:-1]
    diag = H[:, 0]
    scale = diag.diagonal(dim1=-2, dim2=-1).abs().amax().clamp_min(torch.finfo(H.dtype).tiny)
    asym = (diag - diag.transpose(-1, -2)).abs().amax()
    if asym > 1e-9 * scale:
        raise ValueError(f"cost term '{name}': expected symmetric diagonal curvature blocks, got an asymmetry of "
                         f"{float(asym):.3g} (largest diagonal entry {float(scale):.3g})")
    shifted = H.clone()
    shifted[:, 0] = diag + 1e-9 * scale * torch.eye(H.shape[-1], dtype=H.dtype, device=H.device)
    ok = BlockBandedCholesky(shifted, check=False).ok
    if not bool(ok.all()):
        b = int((~ok.reshape(-1)).nonzero()[0])
        raise ValueError(f"cost term '{name}': expected a positive-semidefinite curvature, got an indefinite one at "
                         f"the initial trajectory (problem {b}); return a Gauss–Newton curvature JᵀJ, or None")
