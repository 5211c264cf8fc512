"""The daemon's commands: `serve` (the planning daemon) and `worker` (a worker on another host
that joins it through Zenoh). Argument parsing, the process's signals and the printed lines
here; the wiring is metaplanner.app's (app.daemon, app.run_worker)."""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import signal
import threading
from pathlib import Path
from typing import Any

from metaplanner.constants import (
    DEFAULT_ENDPOINT,
    DEFAULT_NAMESPACE,
    DEFAULT_SCENARIO,
    RACE_MAX_DEADLINE_MS,
    RACE_MAX_QUEUED,
    RACE_STALE_RESTART_S,
    WORKER_NICE,
)
from metaplanner.errors import MetaplannerError
from metaplanner.guidance.haptics import GuidanceConfig
from metaplanner.guidance.tracking import TrackingConfig


def add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="run the planning daemon (Zenoh API, loopback by default)")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--scenario", help=f"a built-in scenario or a scenario file (default: {DEFAULT_SCENARIO})"
    )
    src.add_argument(
        "--robot", metavar="FILE", help="a robot file (TOML or URDF); use with --scene"
    )
    p.add_argument(
        "--scene",
        metavar="FILE",
        help="obstacles (and optionally start, goal) as a scenario-style TOML without `robot`",
    )
    p.add_argument(
        "--namespace", default=DEFAULT_NAMESPACE, help="key prefix (default: %(default)s)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        help="worker processes, one per core (default: %(default)s)",
    )
    p.add_argument("--policy", default="adaptive", help="allocation policy (default: %(default)s)")
    p.add_argument(
        "--arms",
        metavar="ARM,ARM,...",
        help="the single-query arms the policy races, registry names (`metaplanner arms`), "
        "OMPL's included (default: RACE_DEFAULT_ARMS: the paper's four RRTs)",
    )
    p.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        help=f"listen endpoint, repeatable (default: {DEFAULT_ENDPOINT}; overrides the config file's)",
    )
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh JSON5 config (router mode, TLS, access control, other endpoints): the way to serve beyond loopback",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the supervisor's random choices")
    p.add_argument(
        "--max-deadline-ms",
        type=float,
        default=RACE_MAX_DEADLINE_MS,
        metavar="MS",
        help="longest deadline a plan request may ask for; longer ones are invalid_request (default: %(default)g)",
    )
    p.add_argument(
        "--max-queued",
        type=int,
        default=RACE_MAX_QUEUED,
        metavar="N",
        help="plan requests that may wait for the cores at once; more are answered busy (default: %(default)s)",
    )
    p.add_argument(
        "--no-reachability",
        dest="reachability",
        action="store_false",
        help="never answer a query infeasible from the scene's grid at resolution (every unreachable query then runs to its deadline)",
    )
    p.add_argument(
        "--no-share-cores",
        dest="share_cores",
        action="store_false",
        help="race every query on every core, one query at a time, even while others wait (default: while queries wait, each race gets one core and they run side by side, for throughput)",
    )
    p.add_argument(
        "--worker-nice",
        type=int,
        default=WORKER_NICE,
        metavar="N",
        help="niceness the local workers add once ready, so the daemon answers on time on a machine whose cores they fill (0: the daemon's own priority, for a computer that only plans; default: %(default)s)",
    )
    p.add_argument(
        "--restart-stale-ms",
        default=f"{RACE_STALE_RESTART_S * 1000.0:g}",
        metavar="MS",
        help="a scene change restarts a race's round that has run this long on an older scene, doubling per restart of one race; 'never' lets jobs finish against the scene they started on (default: %(default)s)",
    )
    p.add_argument(
        "--rrd", metavar="FILE", help="record the races to a Rerun .rrd file (dashboard)"
    )
    p.add_argument(
        "--rerun-connect",
        metavar="URL",
        help="stream the dashboard to a running Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy",
    )
    p.add_argument(
        "--worker-secret-file",
        metavar="FILE",
        help="shared secret remote workers must prove to get a slot (at least 16 bytes, e.g. `openssl rand -hex 32`); without it no remote worker is admitted",
    )
    p.add_argument(
        "--stats-file",
        metavar="FILE",
        help="keep the planners' time-to-solution statistics in FILE across restarts: read at start (if there), saved every minute and at shutdown, so a restarted daemon does not explore every arm again (a file of another scenario is an error)",
    )
    add_dynamic_args(p)
    p.set_defaults(func=cmd_serve)


# -- issue 11: tracked obstacles and guidance, shared by `serve` and `play --in-process` ------
def add_dynamic_args(p: argparse.ArgumentParser) -> None:
    from metaplanner import constants as C

    p.add_argument(
        "--guidance-max-force",
        type=float,
        default=C.GUIDANCE_MAX_FORCE_N,
        metavar="N",
        help="bound on the guidance force [N] (default: %(default)s, SamPP section 5)",
    )
    p.add_argument(
        "--track-horizon-s",
        type=float,
        default=C.TRACK_HORIZON_S,
        metavar="S",
        help="tracked obstacles are placed where they are predicted this far ahead [s] (default: %(default)s)",
    )
    p.add_argument(
        "--track-expire-s",
        type=float,
        default=C.TRACK_EXPIRE_S,
        metavar="S",
        help="a track not observed for this long leaves the scene [s] (default: %(default)s)",
    )


def dynamic_configs(args: argparse.Namespace) -> tuple[GuidanceConfig, TrackingConfig]:
    """The guidance bound and the track timing of add_dynamic_args' options."""
    try:
        return (
            GuidanceConfig(max_force=args.guidance_max_force),
            TrackingConfig(horizon_s=args.track_horizon_s, expire_s=args.track_expire_s),
        )
    except ValueError as e:
        raise MetaplannerError(str(e)) from None


def _restart_stale_s(text: str) -> float:
    """`--restart-stale-ms`: a positive number of milliseconds, or `never` [s]."""
    if text.strip().lower() == "never":
        return float("inf")
    try:
        ms = float(text)
    except ValueError:
        ms = math.nan
    if not (math.isfinite(ms) and ms > 0):
        raise MetaplannerError(
            f"--restart-stale-ms: expected milliseconds > 0 or 'never', got {text!r}"
        )
    return ms / 1000.0


def parse_arms(text: str | None) -> tuple[str, ...] | None:
    """`--arms ARM,ARM,...` as a tuple (None: the default portfolio)."""
    if text is None:
        return None
    arms = tuple(a.strip() for a in text.split(",") if a.strip())
    if not arms:
        raise MetaplannerError("--arms: name at least one arm (ARM,ARM,...)")
    return arms


def cmd_serve(args: argparse.Namespace) -> int:
    from metaplanner import app
    from metaplanner.race.worker import startup_heap_frozen

    if (args.robot is None) != (args.scene is None):
        raise MetaplannerError("--robot and --scene go together")
    if args.workers < 1:
        raise MetaplannerError("--workers must be >= 1")
    if not 0 <= args.worker_nice <= 19:
        raise MetaplannerError(f"--worker-nice must be in [0, 19], got {args.worker_nice}")
    if args.zenoh_config and not Path(args.zenoh_config).is_file():
        raise MetaplannerError(f"--zenoh-config {args.zenoh_config}: no such file")
    guidance, tracking = dynamic_configs(args)
    try:
        config = _serve_config(args, guidance, tracking)
    except ValueError as e:
        raise MetaplannerError(str(e)) from None
    # the handlers are in place before anything starts: a signal that arrives while the
    # daemon starts (the workers take seconds) stops it once it is up, through the same
    # orderly shutdown, instead of a KeyboardInterrupt inside a half-started stack
    stop = threading.Event()
    _on_signals(stop)
    print(
        "metaplanner: starting (a first start compiles the collision kernels, about two minutes)",
        flush=True,
    )
    with app.daemon(config) as d:
        sc = d.scenario
        where = ", ".join(d.endpoints) or "(no listen endpoint: connect out only)"
        print(
            f"metaplanner: serving scenario {sc.name!r} ({sc.robot.dof} DOF, {len(sc.obstacles)} obstacles) with {config.workers} workers, policy {config.policy}",
            flush=True,
        )
        print(
            f"metaplanner: listening on {where}, namespace {config.namespace!r}; liveliness token {d.alive_key}",
            flush=True,
        )
        if config.stats_file is not None:
            kept = (
                f"{d.stats_restored} samples restored from"
                if d.stats_restored is not None
                else "none yet; kept from now on in"
            )
            print(f"metaplanner: statistics: {kept} {config.stats_file}", flush=True)
        print("metaplanner: ready (Ctrl-C or SIGTERM to stop)", flush=True)
        try:
            with startup_heap_frozen():  # this process is the daemon's alone
                while not stop.wait(0.5):
                    pass
        finally:
            print("metaplanner: shutting down", flush=True)
    print("metaplanner: stopped", flush=True)
    return 0


def _serve_config(
    args: argparse.Namespace, guidance: GuidanceConfig, tracking: TrackingConfig
) -> Any:
    """serve's options as an app.DaemonConfig (a bad value raises ValueError)."""
    from metaplanner import app

    return app.DaemonConfig(
        scenario=args.scenario or DEFAULT_SCENARIO,
        robot_file=Path(args.robot) if args.robot else None,
        scene_file=Path(args.scene) if args.scene else None,
        namespace=args.namespace,
        workers=args.workers,
        policy=args.policy,
        seed=args.seed,
        listen=tuple(args.listen) if args.listen else None,
        zenoh_config=Path(args.zenoh_config) if args.zenoh_config else None,
        rrd=Path(args.rrd) if args.rrd else None,
        rerun_connect=args.rerun_connect,
        guidance=guidance,
        tracking=tracking,
        max_deadline_ms=args.max_deadline_ms,
        max_queued=args.max_queued,
        reachability=args.reachability,
        restart_stale_s=_restart_stale_s(args.restart_stale_ms),
        worker_nice=args.worker_nice,
        share_cores=args.share_cores,
        arms=parse_arms(args.arms),
        worker_secret_file=_secret_file(args.worker_secret_file),
        stats_file=Path(args.stats_file) if args.stats_file else None,
    )


def _on_signals(stop: threading.Event) -> None:
    def handler(signum: int, frame: Any) -> None:
        if stop.is_set():  # a second signal: leave now
            os._exit(128 + signum)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def cmd_worker(args: argparse.Namespace) -> int:
    from metaplanner import app

    config = app.WorkerConfig(
        connect=args.connect,
        namespace=args.namespace,
        id=args.id,
        zenoh_config=Path(args.zenoh_config) if args.zenoh_config else None,
        secret_file=_secret_file(args.secret_file),
    )
    signal.signal(signal.SIGTERM, _interrupt)

    def ready(wid: str) -> None:
        print(
            f"metaplanner worker {wid}: joined namespace {args.namespace!r} via {args.connect or args.zenoh_config}",
            flush=True,
        )

    with contextlib.suppress(KeyboardInterrupt):
        app.run_worker(config, on_ready=ready)
    return 0


def _secret_file(path: str | None) -> Path | None:
    """The worker secret file, read once here so a missing or short secret stops the command
    with a clear error before anything starts (the message never shows the secret)."""
    if path is None:
        return None
    from metaplanner.adapters.zenoh.workers import read_secret

    try:
        read_secret(path)
    except ValueError as e:
        raise MetaplannerError(str(e)) from None
    return Path(path)


def _interrupt(signum: int, frame: Any) -> None:
    """SIGTERM ends a worker the way Ctrl-C does."""
    raise KeyboardInterrupt


def add_worker(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "worker", help="a worker on another host that joins a running daemon through Zenoh"
    )
    p.add_argument(
        "--connect", help="the daemon's (or a router's) endpoint, e.g. tcp/10.0.0.5:7447"
    )
    p.add_argument("--namespace", default="metaplanner")
    p.add_argument("--id", help="worker id (default: random)")
    p.add_argument("--zenoh-config", help="a Zenoh JSON5 config file (TLS, access control, ...)")
    p.add_argument(
        "--secret-file",
        metavar="FILE",
        help="the daemon's shared worker secret (its serve --worker-secret-file); without it the daemon refuses this worker",
    )
    p.set_defaults(func=cmd_worker)


#: The registrars, for metaplanner.cli.main's SUBCOMMANDS.
DAEMON_SUBCOMMANDS = [add_serve, add_worker]
