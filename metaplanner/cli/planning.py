"""The planning commands, in process (no daemon): `solve`, `arms`, `cspace`, `scenarios`.
Argument parsing and output here; the scenario, world and arms come from metaplanner.app."""

from __future__ import annotations

import argparse
import json
from typing import Any

from metaplanner.errors import MetaplannerError
from metaplanner.planning.params import parse_param_value


def param_overrides(items: list[str] | None, flag: str = "--param") -> dict[str, Any]:
    """`name=value` items as overrides (the values as parse_param_value reads them)."""
    out: dict[str, Any] = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise MetaplannerError(f"{flag} expects name=value, got {item!r}")
        out[name.strip()] = parse_param_value(value)
    return out


def cmd_solve(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.planning.solving import solve

    sc = app.scenario(args.scenario)
    world = app.world_for(sc)
    spec = app.registry().get(args.planner)
    r = solve(
        world,
        spec,
        sc.start,
        sc.goal,
        params=param_overrides(args.param),
        seed=args.seed,
        budget_ms=args.budget_ms,
    )
    if args.json:
        print(json.dumps({"scenario": sc.name, **r.to_dict(with_path=True)}))
    else:
        stages = ""
        if r.build_time_ms is not None:
            stages = (
                f" (processing {r.build_time_ms:.2f} ms, query {r.query_time_ms or 0.0:.2f} ms)"
            )
        print(f"scenario     {sc.name} ({sc.robot.dof} DOF, {len(sc.obstacles)} obstacles)")
        print(f"arm          {r.arm}  seed {r.seed}")
        print(f"status       {r.status.value}{'  ' + r.message if r.message else ''}")
        print(
            f"time         {r.solve_time_ms:.2f} ms planning{stages}, {r.total_time_ms:.2f} ms total"
        )
        print(f"checks       {r.state_checks} states, {r.motion_checks} motions")
        if r.solved:
            print(
                f"path         {len(r.path)} waypoints, length {r.path_length_norm:.1f} steps "
                f"(weighted L1 {r.path_length_wl1:.4f}; before shortcutting {r.raw_path_length_norm:.1f} steps)"
            )
    return 0 if r.solved else 1


def cmd_arms(args: argparse.Namespace) -> int:
    from metaplanner import app

    specs = app.registry().specs()
    if args.json:
        print(json.dumps([s.describe() for s in specs], indent=2))
        return 0
    for s in specs:
        flags = ", ".join(
            f for f, on in (("multi-query", s.multi_query), ("seeded", s.deterministic)) if on
        )
        print(f"{s.name}  [{s.family}{'; ' + flags if flags else ''}]  {s.summary}")
        for p in s.defaults.describe():
            lo, hi = p["range"]
            unit = f" {p['unit']}" if p["unit"] else ""
            print(f"    {p['name']} = {p['default']!r}{unit}  range [{lo}, {hi}]  {p['doc']}")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.model.scenario import builtin_names

    rows = []
    for name in builtin_names():
        sc = app.scenario(name)
        rows.append(
            {
                "name": sc.name,
                "dof": sc.robot.dof,
                "parts": len(sc.robot.parts),
                "obstacles": len(sc.obstacles),
                "tags": list(sc.tags),
                "description": sc.description,
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(r["name"]) for r in rows)
    print(f"{'scenario':<{width}}  dof  parts  obstacles  description")
    for r in rows:
        print(
            f"{r['name']:<{width}}  {r['dof']:>3}  {r['parts']:>5}  {r['obstacles']:>9}  {r['description']}"
        )
    return 0


def cmd_cspace(args: argparse.Namespace) -> int:
    from pathlib import Path

    from metaplanner import app
    from metaplanner.adapters.matplotlib.cspace_plot import render_cspace
    from metaplanner.planning.cspace import cspace_grid, free_components
    from metaplanner.planning.solving import solve

    sc = app.scenario(args.scenario)
    if sc.robot.dof != 2:
        raise MetaplannerError(
            f"{sc.name}: the C-space picture needs a 2-DOF robot, this one has {sc.robot.dof}"
        )
    world = app.world_for(sc)
    grid, extent = cspace_grid(world, args.resolution)
    path = None
    if args.planner:
        r = solve(
            world,
            app.registry().get(args.planner),
            sc.start,
            sc.goal,
            seed=args.seed,
            budget_ms=args.budget_ms,
        )
        path = r.path if r.solved else None
        print(f"{args.planner}: {r.status.value} in {r.total_time_ms:.1f} ms")
    _, areas = free_components(grid)
    render_cspace(
        grid,
        extent,
        Path(args.out),
        sc.start,
        sc.goal,
        path,
        title=sc.name,
        joint_names=sc.robot.joint_names,
    )
    print(
        f"{args.out}: {args.resolution}x{args.resolution} cells, {grid.mean():.1%} free, {areas} free area(s)"
    )
    return 0


def add_cspace(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cspace", help="C-space picture of a 2-DOF scenario (free / colliding, start, goal, path)"
    )
    p.add_argument("scenario")
    p.add_argument("--out", required=True, help="PNG file")
    p.add_argument("--resolution", type=int, default=200)
    p.add_argument("--planner", help="also plan with this arm and draw the path")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget-ms", type=float, default=5000.0)
    p.set_defaults(func=cmd_cspace)


def add_solve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("solve", help="one in-process solve of a scenario with one arm")
    p.add_argument("scenario", help="a scenario file or the name of a built-in scenario")
    p.add_argument("--planner", required=True, help="arm name (see `metaplanner arms`)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--budget-ms", type=float, default=5000.0)
    p.add_argument(
        "--param", action="append", metavar="NAME=VALUE", help="override an arm parameter"
    )
    p.add_argument("--json", action="store_true", help="print the result (with the path) as JSON")
    p.set_defaults(func=cmd_solve)


def add_arms(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("arms", help="list arms with their parameters, defaults and ranges")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_arms)


def add_scenarios(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "scenarios", help="list built-in scenarios with DOF, part and obstacle counts"
    )
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_scenarios)


#: The registrars, for metaplanner.cli.main's SUBCOMMANDS.
PLANNING_SUBCOMMANDS = [add_solve, add_arms, add_cspace, add_scenarios]
