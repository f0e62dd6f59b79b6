"""Randomized stress run: 1,000 planning problems, every result checked independently.

Covers (fixed numpy seed, so every run plans the same problems):

* 800 problems on the planar 3-link arm (2-D scenes of circles and oriented rectangles) and
  200 on the 7-DOF Panda (3-D scenes of spheres, oriented boxes and solid cylinders with
  random axes), planned in batches of 50-150 with ``Planner.plan`` and per-problem scenes
  (``Scene.stack``) and per-problem weights (B, 4);
* both methods: CHOMP (no guide) and tgo with guides fitted by ``TrajectoryDistribution`` on
  random smooth demonstrations (unconditioned, B = 1, and conditioned on each problem's goal,
  B guides) or on the shipped planar demonstrations;
* random starts/goals within the joint limits, some exactly on or within 1e-9 rad of a limit;
  initial trajectories that are straight lines or bent (interior waypoints may leave the
  limits, which the planner must project back); obstacles placed on the initial path (so some
  plans must avoid and some fail), at random, or on the start configuration (start in
  collision: no plan can be collision-free); empty scenes;
* random obstacle weights over 1-1e4, a few extreme ones (1e6, smoothness 1e-3 or 1e3),
  demonstration and manipulability weights for tgo, and batches with large step sizes.

In every case it asserts: a finite trajectory and cost history (non-increasing), start and
goal unchanged, no joint-limit violation (against ``robot.lower`` / ``robot.upper``, 1e-12),
and that ``collision_free`` / ``min_clearance`` agree with an independent dense check written
here: 10 samples per segment of the joint-space linear interpolation, body-sphere centres from
pytorch-kinematics' own forward kinematics (its URDF parser and ``Chain.forward_kinematics``,
not tgo's ``KinematicTree``), exact signed distances in numpy. Clearances agree to 1e-9.

Why a float64 pytorch-kinematics chain is built here instead of using ``robot._chain64``:
``pk.build_chain_from_urdf`` stores joint origins in float32 (``_chain64`` is float32), which
moves the Panda's body spheres by ~3e-8 m, above the 1e-9 tolerance. :func:`pk_chain64` runs
the same parser and FK with the constants kept in float64 (checked against ``_chain64`` to
float32 precision, and exactly for the planar arm whose constants are float32-exact).

Sphere scenes keep at most ``tgo.scene.signed_distance.EXACT_SPHERES`` spheres per problem: above that the
scene searches the nearest sphere in float32 (documented ~1e-6 m ties), which a 1e-9
comparison would flag.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import time
import warnings

import numpy as np
import pytest
import torch

import pytorch_kinematics.frame as pk_frame
import pytorch_kinematics.transforms as pk_tf
import pytorch_kinematics.urdf as pk_urdf
from pytorch_kinematics.chain import Chain

import tgo
from tgo.scene.signed_distance import EXACT_SPHERES, FAR

pytestmark = pytest.mark.slow

SEED = 20250613
DT = torch.float64
RESOLUTION = 10  # samples per segment of the dense check (the planner's default, set explicitly)
CLEARANCE_TOL = 1e-9
LIMIT_TOL = 1e-12


# ---------------------------------------------------------------------- independent kinematics
def _transform64(origin) -> pk_tf.Transform3d:
    """pytorch-kinematics' ``_convert_transform`` with the constants kept in float64."""
    if origin is None:
        return pk_tf.Transform3d(dtype=DT)
    rpy = torch.tensor(origin.rpy, dtype=DT)
    return pk_tf.Transform3d(rot=pk_tf.quaternion_from_euler(rpy, "sxyz"), pos=torch.tensor(origin.xyz, dtype=DT), dtype=DT)


def pk_chain64(urdf: str) -> Chain:
    """A pytorch-kinematics chain of ``urdf`` built by its own parser, in float64 throughout."""
    model = pk_urdf.URDF.from_xml_string(urdf)
    children = {j.child for j in model.joints}
    root_link = model.link_map[next(j.parent for j in model.joints if j.parent not in children)]
    saved = pk_urdf._convert_transform
    pk_urdf._convert_transform = _transform64
    try:
        root = pk_frame.Frame(root_link.name)
        root.joint = pk_frame.Joint(dtype=DT)
        root.link = pk_frame.Link(root_link.name, _transform64(getattr(root_link, "origin", None)))
        root.children = pk_urdf._build_chain_recurse(root, model.link_map, model.joints)
    finally:
        pk_urdf._convert_transform = saved
    return Chain(root, dtype=DT)


class Reference:
    """Body-sphere centres (S, U, P) of joint configurations (S, D) by pytorch-kinematics."""

    def __init__(self, robot: tgo.Robot):
        self.robot = robot
        self.chain = pk_chain64(robot.urdf)
        assert self.chain.get_joint_parameter_names() == robot.joint_names
        self.links = np.asarray(robot.body.links)
        self.offsets = np.asarray(robot.body.offsets, dtype=np.float64)  # (U, 3)
        self.radii = np.asarray(robot.body.radii, dtype=np.float64)  # (U,)
        self.axes = list(robot.task_axes)

    def centres(self, q: np.ndarray) -> np.ndarray:
        frames = self.chain.forward_kinematics(torch.as_tensor(q, dtype=DT))
        out = np.empty((q.shape[0], len(self.links), 3))
        for link in dict.fromkeys(self.links):
            idx = np.flatnonzero(self.links == link)
            T = frames[link].get_matrix().numpy()  # (S, 4, 4)
            out[:, idx] = np.einsum("sij,uj->sui", T[:, :3, :3], self.offsets[idx]) + T[:, None, :3, 3]
        return out[..., self.axes]


def fine_configurations(traj: np.ndarray, resolution: int) -> np.ndarray:
    """Joint-space linear interpolation: (N, D) -> ((N-1)·resolution + 1, D)."""
    a = np.arange(resolution, dtype=np.float64)[None, :, None] / resolution
    seg = traj[:-1, None] * (1 - a) + traj[1:, None] * a
    return np.concatenate([seg.reshape(-1, traj.shape[1]), traj[-1:]], 0)


# ---------------------------------------------------------------------- independent distances
def sdf_spheres(x: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    """x (Q, P), centres (K, P), radii (K,) -> (Q, K)."""
    return np.linalg.norm(x[:, None] - c[None], axis=-1) - r[None]


def sdf_boxes(x: np.ndarray, c: np.ndarray, h: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Exact oriented-box SDF; R (K, P, P) columns are the box axes, h (K, P) half sizes."""
    local = np.einsum("qkp,kpi->qki", x[:, None] - c[None], R)  # Rᵀ(x − c)
    q = np.abs(local) - h[None]
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(-1), 0.0)


def sdf_cylinders(x: np.ndarray, c: np.ndarray, u: np.ndarray, r: np.ndarray, hl: np.ndarray) -> np.ndarray:
    """Exact SDF of solid capped cylinders (axis midpoint c, unit axis u, radius r, half length hl)."""
    v = x[:, None] - c[None]  # (Q, K, 3)
    a = (v * u[None]).sum(-1)
    rho = np.linalg.norm(v - a[..., None] * u[None], axis=-1)
    q1, q2 = rho - r[None], np.abs(a) - hl[None]
    outside = np.sqrt(np.maximum(q1, 0.0) ** 2 + np.maximum(q2, 0.0) ** 2)
    return outside + np.minimum(np.maximum(q1, q2), 0.0)


@dataclasses.dataclass
class Obstacles:
    """The numpy copy of one problem's obstacles (the planner sees the Scene built from it)."""

    dim: int
    spheres: tuple = ()  # (centres (K, P), radii (K,))
    boxes: tuple = ()  # (centres (K, P), half sizes (K, P), rotations (K, P, P))
    cylinders: tuple = ()  # (centres (K, 3), axes (K, 3), radii (K,), half lengths (K,))

    @property
    def count(self) -> int:
        return sum(len(p[0]) for p in (self.spheres, self.boxes, self.cylinders) if p)

    def scene(self) -> tgo.Scene:
        parts = []
        if self.spheres:
            parts.append(tgo.Scene.spheres(torch.as_tensor(self.spheres[0]), torch.as_tensor(self.spheres[1])))
        if self.boxes:
            c, h, R = (torch.as_tensor(a) for a in self.boxes)
            parts.append(tgo.Scene.boxes(c, h, R))
        if self.cylinders:
            c, u, r, hl = (torch.as_tensor(a) for a in self.cylinders)
            parts.append(tgo.Scene.cylinders(c, r, hl, axes=u))
        return tgo.Scene.merge(parts) if parts else tgo.Scene.empty(self.dim)

    def distance(self, x: np.ndarray) -> np.ndarray:
        """Signed distance (Q,) to the nearest obstacle; FAR (tgo's "no obstacle") where none."""
        d = np.full(x.shape[0], FAR)
        if self.spheres:
            d = np.minimum(d, sdf_spheres(x, *self.spheres).min(1))
        if self.boxes:
            d = np.minimum(d, sdf_boxes(x, *self.boxes).min(1))
        if self.cylinders:
            d = np.minimum(d, sdf_cylinders(x, *self.cylinders).min(1))
        return d


def reference_clearance(ref: Reference, obstacles: Obstacles, traj: np.ndarray) -> float:
    """min over the dense samples and body spheres of (signed distance − sphere radius)."""
    x = ref.centres(fine_configurations(traj, RESOLUTION))  # (S, U, P)
    S, U, P = x.shape
    d = obstacles.distance(x.reshape(-1, P)).reshape(S, U)
    return float((d - ref.radii[None]).min())


# ---------------------------------------------------------------------- random problems
def random_rotation(rng: np.random.Generator, P: int) -> np.ndarray:
    if P == 2:
        a = rng.uniform(-math.pi, math.pi)
        return np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(Rr))[None]
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q


def random_endpoints(rng, lo, hi, B):
    """Starts and goals (B, D) in the limits; ~15% with joints exactly on or just inside a limit,
    ~15% of short motions."""
    D = lo.shape[0]
    start = rng.uniform(lo, hi, size=(B, D))
    goal = rng.uniform(lo, hi, size=(B, D))
    for b in range(B):
        kind = rng.uniform()
        if kind < 0.15:
            for q in (start[b], goal[b]):
                for j in np.flatnonzero(rng.uniform(size=D) < 0.4):
                    inset = rng.choice([0.0, 1e-12, 1e-9, 1e-3])
                    q[j] = lo[j] + inset if rng.uniform() < 0.5 else hi[j] - inset
        elif kind < 0.3:
            goal[b] = np.clip(start[b] + rng.normal(scale=0.15, size=D), lo, hi)
    return start, goal


def initial_trajectories(rng, start, goal, N, lo, hi):
    """Straight lines; ~25% bent by a random sine (interior waypoints may leave the limits)."""
    s = np.linspace(0.0, 1.0, N)[None, :, None]
    traj = start[:, None] + s * (goal - start)[:, None]
    bent = rng.uniform(size=start.shape[0]) < 0.25
    bend = rng.normal(scale=0.6, size=start.shape) * (hi - lo) / (2 * math.pi)
    traj[bent] += (np.sin(math.pi * s) * bend[:, None])[bent]
    traj[:, 0], traj[:, -1] = start, goal
    return traj


def random_demonstrations(rng, lo, hi, M, N):
    """M smooth joint trajectories (M, N, D) in the limits, from start ~A to goal ~B with bends."""
    D = lo.shape[0]
    a, b = rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), size=(2, D))
    t = np.linspace(0.0, 1.0, N)[None, :, None]
    s = np.clip(a + rng.normal(scale=0.1, size=(M, D)), lo, hi)[:, None]
    g = np.clip(b + rng.normal(scale=0.1, size=(M, D)), lo, hi)[:, None]
    bend = rng.normal(scale=0.3, size=(M, 1, D)) * np.sin(math.pi * t) + rng.normal(scale=0.1, size=(M, 1, D)) * np.sin(2 * math.pi * t)
    return np.clip(s + t * (g - s) + bend, lo, hi)


def random_obstacles(rng, robot: tgo.Robot, init: np.ndarray, panda: bool) -> tuple[Obstacles, str]:
    """Obstacles on the initial path (body spheres at interior phases), at random, and on ~12%
    of problems one on the start configuration; ~4% empty scenes."""
    P = robot.task_dim
    if rng.uniform() < 0.04:
        return Obstacles(P), "empty"
    x = robot.kinematic_state(torch.as_tensor(init)[None]).positions[0, :, 1:].numpy()  # (N, U, P)
    N, U = x.shape[:2]
    on_start = rng.uniform() < 0.12

    def place(k: int) -> np.ndarray:
        c = np.empty((k, P))
        for i in range(k):
            r = rng.uniform()
            if r < 0.55:  # on the initial path
                c[i] = x[rng.integers(round(0.15 * N), round(0.85 * N)), rng.integers(U)] + rng.normal(scale=0.03, size=P)
            elif panda:
                c[i] = rng.uniform([-0.8, -0.8, 0.0], [0.8, 0.8, 1.2])
            else:
                rad, ang = 1.4 * math.sqrt(rng.uniform()), rng.uniform(-math.pi, math.pi)
                c[i] = [rad * math.cos(ang), rad * math.sin(ang)]
        return c

    scale = 0.6 if panda else 1.0
    crowded = rng.uniform() < 0.2  # most scenes hold 1-4 obstacles, some up to 8 spheres + boxes
    n_sph = int(rng.integers(0, (5 if panda else EXACT_SPHERES + 1) if crowded else 3))
    n_box = int(rng.integers(0, 4 if crowded else 2))
    n_cyl = int(rng.integers(0, 4 if crowded else 2)) if panda else 0
    if n_sph + n_box + n_cyl == 0 or (on_start and n_sph == 0):
        n_sph = 1
    obs = Obstacles(P)
    c = place(n_sph)
    r = scale * np.exp(rng.uniform(math.log(0.02), math.log(0.25), size=n_sph))
    if on_start:  # the start configuration penetrates this obstacle
        c[0] = x[0, rng.integers(U)] + rng.normal(scale=0.01, size=P)
        r[0] = max(r[0], 0.05)
    if n_sph:
        obs.spheres = (c, r)
    if n_box:
        h = scale * np.exp(rng.uniform(math.log(0.02), math.log(0.2), size=(n_box, P)))
        obs.boxes = (place(n_box), h, np.stack([random_rotation(rng, P) for _ in range(n_box)]))
    if n_cyl:
        u = rng.normal(size=(n_cyl, 3))
        for i in np.flatnonzero(rng.uniform(size=n_cyl) < 0.3):  # exact axes, too
            u[i] = np.eye(3)[rng.integers(3)]
        u /= np.linalg.norm(u, axis=-1, keepdims=True)
        obs.cylinders = (place(n_cyl), u, np.exp(rng.uniform(math.log(0.02), math.log(0.15), size=n_cyl)),
                         np.exp(rng.uniform(math.log(0.03), math.log(0.3), size=n_cyl)))
    assert 0 < obs.count <= 11 and n_sph <= EXACT_SPHERES
    return obs, "start" if on_start else "scene"


def random_weights(rng, B: int, tgo_method: bool, extreme: bool) -> np.ndarray:
    w = np.zeros((B, 4))
    w[:, 0] = 1.0
    w[:, 1] = np.exp(rng.uniform(0.0, math.log(1e4), size=B))
    if tgo_method:
        w[:, 2] = rng.choice([0.0, 0.01, 0.1, 1.0], size=B)
        w[:, 3] = rng.choice([0.0, 0.0, 0.0, 1e-3], size=B)
    if extreme:
        pick = rng.uniform(size=B)
        w[pick < 0.3, 1] = 1e6
        w[(pick >= 0.3) & (pick < 0.45), 0] = 1e-3
        w[(pick >= 0.45) & (pick < 0.6), 0] = 1e3
    return w


@dataclasses.dataclass
class Batch:
    robot: str
    method: str
    size: int
    waypoints: int
    iterations: int
    guide: str = "none"  # none | random | conditioned | shipped
    extreme: bool = False
    config: dict = dataclasses.field(default_factory=dict)


BATCHES = [
    Batch("planar3", "chomp", 100, 24, 20),
    Batch("planar3", "tgo", 150, 24, 20, guide="random"),
    Batch("planar3", "tgo", 150, 24, 20, guide="shipped"),
    Batch("planar3", "tgo", 100, 24, 20, guide="conditioned", extreme=True),
    Batch("planar3", "chomp", 100, 24, 20, extreme=True),
    Batch("planar3", "chomp", 100, 24, 20, config=dict(step="covariant", step_size=50.0, max_step_size=100.0)),
    Batch("planar3", "tgo", 100, 24, 20, guide="random",
          config=dict(step="covariant", step_size=20.0, max_step_size=1e3, step_growth=4.0)),
    Batch("panda", "chomp", 50, 16, 20),
    Batch("panda", "tgo", 50, 16, 20, guide="conditioned"),
    Batch("panda", "tgo", 50, 16, 20, guide="random", extreme=True,
          config=dict(step="covariant", step_size=10.0, max_step_size=100.0)),
    Batch("panda", "chomp", 50, 16, 20, config=dict(damping=1e-3)),  # LM from a tiny damping
]
assert sum(b.size for b in BATCHES) == 1000
assert sum(b.size for b in BATCHES if b.robot == "panda") == 200


def make_guide(rng, robot, batch: Batch, goals: np.ndarray):
    lo, hi = robot.lower.numpy(), robot.upper.numpy()
    N = batch.waypoints
    if batch.guide == "none":
        return None
    if batch.guide == "shipped":
        demos = tgo.Demonstrations.load(tgo.data_path("planar_demos.npz")).align().resample(N)
        return tgo.TrajectoryDistribution(robot, demos).condition()
    demos = torch.as_tensor(random_demonstrations(rng, lo, hi, int(rng.integers(6, 13)), N))
    if batch.guide == "random":
        return tgo.TrajectoryDistribution(robot, demos).condition()
    # contexts: each demo's goal configuration; condition on every problem's goal (B guides)
    dist = tgo.TrajectoryDistribution(robot, demos, contexts=demos[:, -1], bandwidth=2.0)
    return dist.condition(torch.as_tensor(goals))


# ---------------------------------------------------------------------- the test
def test_reference_distances_closed_forms():
    """The numpy SDFs of the reference check on hand-computed values (2-D and 3-D)."""
    c, r = np.array([[1.0, 2.0]]), np.array([0.5])
    assert np.allclose(sdf_spheres(np.array([[1.0, 3.0], [1.0, 2.0]]), c, r)[:, 0], [0.5, -0.5], atol=1e-15)
    a = math.pi / 6  # a rectangle 2 x 1 rotated by 30 degrees about (1, 1)
    R = np.array([[[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]])
    c, h = np.array([[1.0, 1.0]]), np.array([[1.0, 0.5]])
    local = np.array([[0.0, 0.0], [2.0, 0.0], [1.0 + 3.0, 0.5 + 4.0], [0.0, 0.4], [-0.9, 0.0]])
    x = c + local @ R[0].T
    expected = [-0.5, 1.0, 5.0, -0.1, -0.1]
    assert np.allclose(sdf_boxes(x, c, h, R)[:, 0], expected, atol=1e-14)
    u = np.array([[0.0, 0.6, 0.8]])  # cylinder: radius 0.2, half length 0.5 about (0, 0, 1)
    e1, e2 = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.8, -0.6])  # unit vectors normal to u
    c, rad, hl = np.array([[0.0, 0.0, 1.0]]), np.array([0.2]), np.array([0.5])
    x = c + np.array([0.5 * e1, 0.7 * u[0], 0.5 * e2 + 0.8 * u[0], 0.1 * e1 + 0.45 * u[0], np.zeros(3), 0.15 * e2])
    expected = [0.3, 0.2, math.hypot(0.3, 0.3), -0.05, -0.2, -0.05]
    assert np.allclose(sdf_cylinders(x, c, u, rad, hl)[:, 0], expected, atol=1e-14)
    traj = np.array([[0.0, 1.0], [1.0, 3.0], [2.0, 3.0]])
    fine = fine_configurations(traj, 4)
    assert fine.shape == (9, 2) and np.allclose(fine[[0, 4, 8]], traj) and np.allclose(fine[2], [0.5, 2.0])


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: the machine's two cores are shared, and oversubscribed OpenMP
    threads made single batches up to ~15x slower; one thread keeps the run time predictable."""
    saved = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(saved)


@pytest.fixture(scope="module")
def robots():
    out = {}
    for name in ("planar3", "panda"):
        robot = tgo.Robot.builtin(name)
        ref = Reference(robot)
        # the float64 chain is pytorch-kinematics' own chain: same frames as robot._chain64, and
        # the same body spheres to float32 precision of its constants (exactly for planar3)
        chain32 = copy.deepcopy(robot._chain64).to(dtype=DT)
        assert chain32.frame_to_idx == ref.chain.frame_to_idx
        q = torch.as_tensor(np.random.default_rng(0).uniform(robot.lower.numpy(), robot.upper.numpy(), size=(64, robot.dof)))
        f64, f32 = ref.chain.forward_kinematics(q), chain32.forward_kinematics(q)
        err = max(float((f64[l].get_matrix() - f32[l].get_matrix()).abs().max()) for l in set(robot.body.links))
        assert err < (1e-12 if name == "planar3" else 1e-6), (name, err)
        out[name] = (robot, ref)
    return out


def test_stress_1000_random_scenes(robots, record_property):
    t_start = time.perf_counter()
    rng = np.random.default_rng(SEED)
    failures: list[str] = []
    near_zero: list[str] = []
    counts = dict(cases=0, collision_free=0, in_collision=0, backed_off=0, start_in_collision=0, empty=0,
                  converged=0, tight=0, max_clearance_error=0.0)
    per_batch = []
    case = 0
    for bi, batch in enumerate(BATCHES):
        robot, ref = robots[batch.robot]
        lo, hi = robot.lower.numpy(), robot.upper.numpy()
        B, N = batch.size, batch.waypoints
        start, goal = random_endpoints(rng, lo, hi, B)
        init = initial_trajectories(rng, start, goal, N, lo, hi)
        obstacles, kinds = zip(*(random_obstacles(rng, robot, init[b], batch.robot == "panda") for b in range(B)))
        scene = tgo.Scene.stack([o.scene() for o in obstacles])
        weights = random_weights(rng, B, batch.method == "tgo", batch.extreme)
        guide = make_guide(rng, robot, batch, goal)
        config = tgo.PlannerConfig(method=batch.method, iterations=batch.iterations, check_resolution=RESOLUTION, **batch.config)
        res = tgo.Planner(robot, config).plan(torch.as_tensor(init), scene, guide, weights=torch.as_tensor(weights))

        traj = res.trajectory
        assert traj.shape == (B, N, robot.dof) and traj.dtype == DT
        assert res.backed_off is not None and res.backed_off.shape == (B,)
        finite_traj = torch.isfinite(traj).flatten(1).all(1)
        finite_cost = torch.isfinite(res.cost).all(1)
        monotone = (torch.diff(res.cost, dim=1) <= 0).all(1)
        ends = (traj[:, 0] == torch.as_tensor(start)).all(1) & (traj[:, -1] == torch.as_tensor(goal)).all(1)
        in_limits = ((traj >= robot.lower - LIMIT_TOL) & (traj <= robot.upper + LIMIT_TOL)).flatten(1).all(1)
        traj_np = traj.numpy()
        free, clearance = res.collision_free.numpy(), res.min_clearance.numpy()
        for b in range(B):
            tag = f"case {case} (batch {bi}: {batch.robot}/{batch.method}, problem {b}, {obstacles[b].count} obstacles, {kinds[b]})"
            for ok, what in ((finite_traj[b], "non-finite trajectory"), (finite_cost[b], "non-finite cost history"),
                             (monotone[b], "cost history increases"), (ends[b], "start or goal moved"),
                             (in_limits[b], "joint-limit violation"), (res.within_limits[b], "within_limits flag False")):
                if not bool(ok):
                    failures.append(f"{tag}: {what}")
            if not bool(finite_traj[b]):
                case += 1
                continue
            expected = reference_clearance(ref, obstacles[b], traj_np[b])
            err = abs(float(clearance[b]) - expected)
            counts["tight"] += abs(expected) < 1e-2  # the flag hinges on the last centimetre
            counts["max_clearance_error"] = max(counts["max_clearance_error"], err)
            if abs(expected) < CLEARANCE_TOL:
                near_zero.append(f"{tag}: reference clearance {expected:.3e}, planner {clearance[b]:.3e}, flag {bool(free[b])}")
            elif bool(free[b]) != (expected > 0):
                failures.append(f"{tag}: collision_free={bool(free[b])} but the dense reference clearance is {expected:.6g}")
            if err > CLEARANCE_TOL:
                failures.append(f"{tag}: min_clearance {clearance[b]:.12g} vs reference {expected:.12g} (error {err:.3g})")
            if kinds[b] == "start" and expected > 0:
                failures.append(f"{tag}: the start is in collision by construction, yet the reference clearance is {expected:.4g}")
            case += 1
        counts["cases"] += B
        counts["collision_free"] += int(free.sum())
        counts["in_collision"] += int((~free).sum())
        counts["backed_off"] += int(res.backed_off.sum())
        counts["converged"] += int(res.converged.sum())
        counts["start_in_collision"] += sum(k == "start" for k in kinds)
        counts["empty"] += sum(k == "empty" for k in kinds)
        per_batch.append(f"{batch.robot}/{batch.method}/{batch.guide}{'/extreme' if batch.extreme else ''}"
                         f"{'/' + str(batch.config) if batch.config else ''}: free {int(free.sum())}/{B}, "
                         f"backed off {int(res.backed_off.sum())}")

    elapsed = time.perf_counter() - t_start
    summary = (f"stress: {counts['cases']} cases in {elapsed:.1f} s: {counts['collision_free']} collision-free, "
               f"{counts['in_collision']} not, {counts['backed_off']} backed off, {counts['converged']} converged, "
               f"{counts['start_in_collision']} starts in collision, {counts['empty']} empty scenes, "
               f"{counts['tight']} with |clearance| < 1 cm, "
               f"max |clearance error| {counts['max_clearance_error']:.2e}, {len(near_zero)} within {CLEARANCE_TOL:g} of 0")
    print("\n" + summary + "\n  " + "\n  ".join(per_batch))
    for key, value in counts.items():
        record_property(key, value)
    record_property("near_zero_cases", near_zero)
    if near_zero:
        warnings.warn("stress: cases within 1e-9 of zero clearance (flags not compared):\n" + "\n".join(near_zero))
    assert counts["cases"] == 1000
    assert not failures, f"{len(failures)} failures:\n" + "\n".join(failures[:50])
    # both outcomes occur, so the agreement check is not vacuous
    assert counts["collision_free"] >= 50 and counts["in_collision"] >= 50, summary
