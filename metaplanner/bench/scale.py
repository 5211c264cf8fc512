"""`metaplanner bench-scale SCENARIO --obstacles 10,100,1000,1500`: solve time and per-state
cost against the number of obstacles, the C-space's structure kept.

The added obstacles are spheres (SPHERE_RADIUS) scattered, seeded, in a box around
everything the robot can reach (its swept geometry, padded by PAD), but never within reach:
a sphere is kept only when its distance to every swept sample point exceeds its radius plus
a clearance covering the samples' spacing and the motion between swept configurations
(the displacement bound of planning/prm/repair.py times half a grid cell). The sweep is a
grid over the whole C-space, so no configuration can touch a kept sphere; that needs few
joints (at most GRID_MAX_DOF: the door scenarios have two), and a robot with more is refused
rather than given a guarantee that sampling could not keep. The command also checks it: the
verdicts of random states with and without the added spheres are compared and any change
is printed. The sets are nested (the first 10 of the 100, ...), so the rows differ only in
the count.

Solves alternate over the counts seed by seed (the same machine load for every count); an
unsolved run counts as the budget (bench/stats.py).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from metaplanner import app
from metaplanner.bench.stats import Summary
from metaplanner.bench.workspace import COVER, RobotPoints
from metaplanner.constants import MAX_SCENE_OBSTACLES
from metaplanner.errors import MetaplannerError
from metaplanner.model.geometry import Pose, Shape
from metaplanner.model.scenario import Scenario
from metaplanner.model.scene import Obstacle, Scene
from metaplanner.planning.prm.repair import displacement_bound
from metaplanner.planning.solving import solve
from metaplanner.planning.world import World

#: Radius of an added sphere [m]: the size of the -many scenarios' pillar spheres' gaps.
SPHERE_RADIUS = 0.03
#: Spacing of the robot's sample points and of the occupancy grid [m].
SPACING = 0.03
#: The scatter box is the swept geometry's bounding box grown by this [m] on every side.
PAD = 0.4
#: Configurations in the sweep: a grid over the C-space of a robot of up to GRID_MAX_DOF
#: joints (64 x 64 for a door, 16^3 for three joints).
SWEEP_STATES = 4096
GRID_MAX_DOF = 3
#: Random states whose verdicts are compared with and without the added spheres.
VERIFY_STATES = 2000
#: Candidate spheres drawn per sphere asked for before giving up.
MAX_TRIES = 200


@dataclass(frozen=True)
class Scatter:
    """Where added spheres may go: an occupancy grid of the swept robot geometry."""

    origin: np.ndarray  # world position of voxel (0, 0, 0)
    clearance_m: np.ndarray  # (X, Y, Z) distance from each voxel to the nearest swept point
    keep_out_m: float  # a sphere centre must be further than this from the swept geometry
    sweep_margin_m: float  # how far a robot point may move between swept configurations

    @property
    def size(self) -> np.ndarray:
        return np.array(self.clearance_m.shape) * SPACING


def sweep_states(sc: Scenario, world: World) -> tuple[np.ndarray, float]:
    """(configurations, margin [m]): a grid over the C-space and how far any robot point may
    move from the nearest grid configuration (displacement bound times half a cell)."""
    r = sc.robot
    if r.dof > GRID_MAX_DOF:
        raise MetaplannerError(
            f"{sc.name}: bench-scale sweeps the C-space on a grid to keep its spheres out of "
            f"reach, which needs at most {GRID_MAX_DOF} joints; this robot has {r.dof}"
        )
    n = max(2, round(SWEEP_STATES ** (1.0 / r.dof)))
    axes = [np.linspace(a, b, n) for a, b in zip(r.lower, r.upper, strict=True)]
    q = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, r.dof)
    half_cell = 0.5 * float(np.sum(r.weights * (r.upper - r.lower) / (n - 1)))
    return q, displacement_bound(world) * half_cell


def scatter_region(sc: Scenario, world: World) -> Scatter:
    from scipy import ndimage

    states, margin = sweep_states(sc, world)
    points = RobotPoints(sc.robot, SPACING)
    chunks = list(points.swept(states))
    lo = np.min([c.min(axis=0) for c in chunks], axis=0) - PAD
    hi = np.max([c.max(axis=0) for c in chunks], axis=0) + PAD
    shape = np.ceil((hi - lo) / SPACING).astype(int) + 1
    occupied = np.zeros(shape, dtype=bool)
    for c in chunks:
        idx = np.clip(np.round((c - lo) / SPACING).astype(int), 0, shape - 1)
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    clearance = ndimage.distance_transform_edt(~occupied) * SPACING
    # a voxel centre is within SPACING * sqrt(3) / 2 of the point that marked it
    keep_out = SPHERE_RADIUS + margin + COVER * SPACING + SPACING * 3**0.5
    return Scatter(lo, clearance, keep_out, margin)


def scatter_spheres(region: Scatter, count: int, seed: int) -> list[Obstacle]:
    """`count` spheres uniformly in the region's box, each centre further than keep_out from
    the swept geometry (seeded; the first k of a larger set are the set for k)."""
    rng = np.random.default_rng(seed)
    grid = region.clearance_m
    out: list[Obstacle] = []
    tries = 0
    while len(out) < count:
        if tries > MAX_TRIES * max(count, 1):
            raise MetaplannerError(
                f"only {len(out)} of {count} spheres fit around the robot's reach "
                f"({tries} tried); ask for fewer"
            )
        batch = rng.uniform(0.0, 1.0, (max(256, count), 3)) * (region.size - SPACING)
        tries += len(batch)
        idx = np.round(batch / SPACING).astype(int)
        ok = grid[idx[:, 0], idx[:, 1], idx[:, 2]] > region.keep_out_m
        for c in (batch[ok] + region.origin)[: count - len(out)]:
            out.append(
                Obstacle(
                    f"scale{len(out)}",
                    Shape("sphere", radius=SPHERE_RADIUS),
                    Pose(tuple(float(v) for v in c)),  # type: ignore[arg-type]
                )
            )
    return out


@dataclass(frozen=True)
class ScaleRow:
    """One obstacle count: the structure check, the per-state cost and each arm's solves."""

    obstacles: int  # spheres added
    total_obstacles: int
    checked_states: int
    changed_states: int  # verdicts that differ from the scenario without the added spheres
    us_per_state: float  # batched product check of the checked states
    free_fraction: float
    arms: dict[str, Summary] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "obstacles": self.obstacles,
            "total_obstacles": self.total_obstacles,
            "checked_states": self.checked_states,
            "changed_states": self.changed_states,
            "us_per_state": round(self.us_per_state, 3),
            "free_fraction": round(self.free_fraction, 4),
            "arms": {
                a: {
                    "runs": s.runs,
                    "solved": s.solved,
                    "p50_ms": round(s.median, 3),
                    "p95_ms": round(s.p95, 3),
                    "mean_ms": round(s.mean, 3),
                }
                for a, s in self.arms.items()
            },
        }


@dataclass(frozen=True)
class ScaleResult:
    scenario: str
    arms: tuple[str, ...]
    runs: int
    seed: int
    budget_ms: float
    region: Scatter
    rows: tuple[ScaleRow, ...]

    def to_json(self) -> dict[str, Any]:
        return {
            "scenario": self.scenario,
            "arms": list(self.arms),
            "runs": self.runs,
            "seed": self.seed,
            "budget_ms": self.budget_ms,
            "sphere_radius_m": SPHERE_RADIUS,
            "keep_out_m": round(self.region.keep_out_m, 4),
            "rows": [r.to_dict() for r in self.rows],
        }


def _structure(base: World, world: World, q: np.ndarray) -> tuple[int, float, float]:
    """(changed verdicts, us per state of the scaled world's batched check, free fraction)."""
    want = base.validity(q, stop_at_first=False)
    world.validity(q[:32], stop_at_first=False)  # warm-up: first-call costs
    t = time.perf_counter()
    got = world.validity(q, stop_at_first=False)
    us = (time.perf_counter() - t) / len(q) * 1e6
    return int(np.count_nonzero(got != want)), us, float(got.mean())


def bench_scale(
    scenario: str,
    counts: Sequence[int],
    arms: Sequence[str],
    *,
    runs: int,
    seed: int = 0,
    budget_ms: float | None = None,
    on_run: Callable[[int, int], None] | None = None,
) -> ScaleResult:
    """Each count's scene, its structure check and per-state cost, then `runs` solves per arm
    and count (seed s for run s on every count)."""
    from metaplanner.bench.runner import bench_budget_ms

    if not counts or any(c < 0 for c in counts):
        raise MetaplannerError(f"--obstacles needs counts >= 0, got {list(counts)}")
    sc = app.scenario(scenario)
    room = MAX_SCENE_OBSTACLES - len(sc.obstacles)
    if max(counts) > room:
        raise MetaplannerError(
            f"--obstacles {max(counts)}: a scene holds at most {MAX_SCENE_OBSTACLES} obstacles "
            f"(MAX_SCENE_OBSTACLES) and {sc.name} has {len(sc.obstacles)}, so at most {room} "
            "can be added"
        )
    budget = bench_budget_ms(sc, budget_ms)
    specs = [app.registry().get(a) for a in arms]
    base = app.world_for(sc)
    region = scatter_region(sc, base)
    spheres = scatter_spheres(region, max(counts), seed)
    rng = np.random.default_rng(seed + 1)
    q = rng.uniform(sc.robot.lower, sc.robot.upper, (VERIFY_STATES, sc.robot.dof))
    q = np.vstack([sc.start, sc.goal, q])
    worlds = {c: app.world_for(sc, Scene([*sc.obstacles, *spheres[:c]])) for c in counts}
    checks = {c: _structure(base, worlds[c], q) for c in counts}
    times: dict[tuple[int, str], list[tuple[float, bool]]] = {}
    for s in range(runs):
        for c in counts:
            for spec in specs:
                r = solve(worlds[c], spec, sc.start, sc.goal, seed=seed + s, budget_ms=budget)
                times.setdefault((c, spec.name), []).append((r.total_time_ms, r.solved))
            if on_run is not None:
                on_run(c, s)
    rows = []
    for c in counts:
        changed, us, free = checks[c]
        summaries = {
            spec.name: Summary.of(
                (t for t, _ in times[(c, spec.name)]),
                (ok for _, ok in times[(c, spec.name)]),
                budget,
            )
            for spec in specs
        }
        rows.append(ScaleRow(c, len(sc.obstacles) + c, len(q), changed, us, free, summaries))
    return ScaleResult(sc.name, tuple(arms), runs, seed, budget, region, tuple(rows))


def format_scale(res: ScaleResult) -> str:
    lines = [
        f"{res.scenario} + N spheres of radius {SPHERE_RADIUS * 100:g} cm, each centre more than "
        f"{res.region.keep_out_m:.3f} m from the robot's geometry swept over a C-space grid "
        f"(out of reach); {res.runs} runs, "
        f"seed {res.seed}, budget {res.budget_ms:g} ms (an unsolved run counts as the budget)",
    ]
    arm_cols = "".join(f" | {a + ' p50':>16} {'p95':>9} {'solved':>7}" for a in res.arms)
    head = f"{'added':>6} {'total':>6} {'changed':>12} {'us/state':>9} {'free':>5}{arm_cols}"
    lines += [head, "-" * len(head)]
    for r in res.rows:
        cells = "".join(
            f" | {s.median:>16.2f} {s.p95:>9.2f} {f'{s.solved}/{s.runs}':>7}"
            for s in r.arms.values()
        )
        lines.append(
            f"{r.obstacles:>6} {r.total_obstacles:>6} "
            f"{f'{r.changed_states}/{r.checked_states}':>12} {r.us_per_state:>9.2f} "
            f"{r.free_fraction:>5.2f}{cells}"
        )
    first, last = res.rows[0], res.rows[-1]
    if len(res.rows) > 1:
        for arm in res.arms:
            a, b = first.arms[arm], last.arms[arm]
            lines.append(
                f"{arm}: from {first.obstacles} to {last.obstacles} added obstacles, solve p50 "
                f"x{b.median / a.median:.2f}, p95 x{b.p95 / a.p95:.2f}; per-state cost "
                f"x{last.us_per_state / first.us_per_state:.2f} (target: solve time <= 2x)"
            )
    changed = [r for r in res.rows if r.changed_states]
    if changed:
        lines.append(
            "WARNING: the added spheres changed the verdicts of some states: "
            + ", ".join(f"{r.obstacles} added: {r.changed_states}" for r in changed)
        )
    return "\n".join(lines)
