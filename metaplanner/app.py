"""Composition root: wires the adapters (FCL, OMPL, trimesh, URDF, Zenoh, Rerun) into the core.
The one place that knows which implementation backs each contract; only cli/, bench/ and entry
points import it. The daemon's wiring is here too: `daemon(DaemonConfig(...))` builds and
starts the supervisor, the dashboard, the Zenoh server with the service and the remote worker
pool, and shuts them down in order.
"""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from functools import lru_cache, partial
from pathlib import Path
from typing import TYPE_CHECKING

from metaplanner.adapters.fcl.world import CollisionWorld
from metaplanner.adapters.meshes import load_mesh
from metaplanner.constants import (
    DEFAULT_ENDPOINT,
    DEFAULT_NAMESPACE,
    DEFAULT_SCENARIO,
    MAX_DEADLINE_MS,
    RACE_MAX_DEADLINE_MS,
    RACE_MAX_QUEUED,
    RACE_STALE_RESTART_S,
    WORKER_NICE,
)
from metaplanner.errors import MetaplannerError
from metaplanner.guidance.haptics import GuidanceConfig
from metaplanner.guidance.tracking import TrackingConfig, Tracks
from metaplanner.model.files.scenarios import served_scenario, write_scenario
from metaplanner.model.robot import Robot
from metaplanner.model.scenario import Scenario, load_robot, load_scenario
from metaplanner.model.scene import Scene
from metaplanner.planning.arms import ArmRegistry
from metaplanner.race import stats_file
from metaplanner.race.environment import RaceEnvironment

if TYPE_CHECKING:  # the race and Zenoh are imported where the daemon is built
    import zenoh

    from metaplanner.adapters.rerun.dashboard import Dashboard
    from metaplanner.adapters.zenoh.server import ZenohServer
    from metaplanner.race.supervisor import Supervisor, SupervisorConfig, WorkerFactory
    from metaplanner.service.handlers import Service


def _urdf_loader(path):  # imported lazily: yourdfpy is only needed for URDF robots
    from metaplanner.adapters.urdf.importer import load_urdf

    return load_urdf(path, mesh_loader=load_mesh)


def scenario(name_or_path: str) -> Scenario:
    return load_scenario(name_or_path, mesh_loader=load_mesh, urdf_loader=_urdf_loader)


def robot(path: Path) -> Robot:
    """A robot file, TOML or URDF, with its meshes."""
    return load_robot(path, mesh_loader=load_mesh, urdf_loader=_urdf_loader)


def write_served_scenario(robot_file: Path, scene_file: Path, out_dir: Path) -> Path:
    """The scenario file of `serve --robot FILE --scene FILE`, written into out_dir (the
    workers load their scenario by path, also when they respawn)."""
    for p in (robot_file, scene_file):
        if not Path(p).is_file():
            raise MetaplannerError(f"{Path(p).resolve()}: no such file")
    f = served_scenario(robot_file, scene_file, robot(robot_file), load_mesh)
    return write_scenario(f, out_dir)


def world_for(sc: Scenario, scene: Scene | None = None) -> CollisionWorld:
    """The collision world of a scenario (its own scene unless given). The process's first
    one loads the compiled kernels (or compiles them, minutes on a cold cache) before any
    timed work: loaded lazily, a first solve paid it inside its budget, where no stop or
    cancel reaches it."""
    from metaplanner.planning.collision.warmup import warm_up_once

    warm_up_once()
    return CollisionWorld(sc.robot, scene if scene is not None else sc.scene())


@lru_cache(maxsize=1)
def registry() -> ArmRegistry:
    """Every arm: the paper's native RRT and PRM arms first, then OMPL's planners."""
    from metaplanner.adapters.ompl.arms import ompl_arm_specs
    from metaplanner.planning.prm.arms import roadmap_arm_specs
    from metaplanner.planning.rrt import rrt_arm_specs

    return ArmRegistry([*rrt_arm_specs(), *roadmap_arm_specs(), *ompl_arm_specs()])


# -- the daemon: `metaplanner serve` and `metaplanner worker` ----------------------------------
@dataclass(frozen=True)
class DaemonConfig:
    """What `metaplanner serve` runs. scenario: a built-in name or a scenario file; robot_file
    with scene_file: serve those instead (written into a scenario file in a temporary
    directory that lives as long as the daemon). workers: worker processes, one per core.
    policy: the allocation policy. seed: of the supervisor's random choices. listen: Zenoh
    listen endpoints (None: the config file's, or DEFAULT_ENDPOINT without a file).
    zenoh_config: a Zenoh JSON5 file (router mode, TLS, access control, other endpoints).
    rrd / rerun_connect / rerun_spawn: record the races to a Rerun .rrd file / stream them to
    a viewer / spawn a viewer. guidance: the `<ns>/guidance` force's bound and shape;
    tracking: the timing of tracked obstacles (`<ns>/observations`). max_deadline_ms: the
    longest deadline a plan request may ask for; reachability: answer unreachable queries
    `infeasible` from the scene's grid (SupervisorConfig); max_queued: plan requests that may wait for
    the cores at once (SupervisorConfig); restart_stale_s: a scene change restarts a race's
    round that ran this long on an older scene (SupervisorConfig); worker_nice: niceness the
    local workers add once ready (SupervisorConfig); share_cores: one core per race while
    queries wait (SupervisorConfig)."""

    scenario: str = DEFAULT_SCENARIO
    robot_file: Path | None = None
    scene_file: Path | None = None
    namespace: str = DEFAULT_NAMESPACE
    workers: int = 2
    policy: str = "adaptive"
    seed: int = 0
    listen: tuple[str, ...] | None = None
    zenoh_config: Path | None = None
    rrd: Path | None = None
    rerun_connect: str | None = None
    rerun_spawn: bool = False
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    arms: tuple[str, ...] | None = None
    max_deadline_ms: float = RACE_MAX_DEADLINE_MS
    max_queued: int = RACE_MAX_QUEUED
    reachability: bool = True
    restart_stale_s: float = RACE_STALE_RESTART_S
    worker_nice: int = WORKER_NICE
    share_cores: bool = True
    #: the shared secret remote workers must prove (none: no remote worker is admitted)
    worker_secret_file: Path | None = None
    #: the statistics kept across restarts (race/stats_file.py; none: every start is cold)
    stats_file: Path | None = None

    def __post_init__(self) -> None:
        if (self.robot_file is None) != (self.scene_file is None):
            raise ValueError("robot_file and scene_file go together")
        if self.arms is not None:
            if not self.arms:
                raise ValueError("arms: name at least one arm")
            if len(set(self.arms)) != len(self.arms):
                raise ValueError(f"arms: {', '.join(self.arms)} names an arm twice")
            known = registry()
            for a in self.arms:
                known.get(a)  # UnknownArmError lists the valid names
        if not 0 < self.max_deadline_ms <= MAX_DEADLINE_MS:
            raise ValueError(f"max_deadline_ms must be in (0, {MAX_DEADLINE_MS:g}]")
        if self.max_queued < 1:
            raise ValueError("max_queued must be >= 1")


@dataclass(frozen=True)
class Daemon:
    """A serving daemon, as daemon() started it. endpoints: where it listens, as configured."""

    config: DaemonConfig
    supervisor: Supervisor
    server: ZenohServer
    dashboard: Dashboard | None
    endpoints: tuple[str, ...]
    #: samples restored from the stats file (None: no file given, or none there yet)
    stats_restored: int | None = None

    @property
    def scenario(self) -> Scenario:
        return self.supervisor.scenario

    @property
    def alive_key(self) -> str:
        """The liveliness token clients wait for."""
        return self.server.keys.alive


@contextmanager
def daemon(config: DaemonConfig) -> Iterator[Daemon]:
    """Start the daemon: its scenario, the supervisor, the dashboard (if asked), the Zenoh
    session (a busy endpoint fails before any worker starts), the workers, the service on the
    keys (the liveliness token last), the remote worker pool. On exit, and when a step fails,
    what was started is shut down in reverse: remote workers, the server (token first, then
    the keys, the open replies, the service's supervisor and its workers, the session), the
    dashboard, the temporary scenario. A user's mistake (a bad namespace, a busy endpoint, a
    worker that does not come up, a malformed file) is a MetaplannerError."""
    with ExitStack() as stack:
        try:
            started = _start_daemon(config, stack)
        except MetaplannerError:
            raise
        except (ValueError, TimeoutError) as e:
            raise MetaplannerError(str(e)) from None
        except Exception as e:  # e.g. zenoh: the endpoint is in use
            raise MetaplannerError(f"cannot serve: {type(e).__name__}: {e}") from None
        yield started


def _start_daemon(config: DaemonConfig, stack: ExitStack) -> Daemon:
    from metaplanner.adapters.zenoh.server import ZenohServer, check_namespace, listen_endpoints
    from metaplanner.adapters.zenoh.workers import RemoteWorkerPool

    namespace = check_namespace(config.namespace)
    zenoh_config = _zenoh_config(config)
    scenario = stack.enter_context(_daemon_scenario(config))
    sup = _daemon_supervisor(config, scenario)
    restored = None
    if config.stats_file is not None:  # before the supervisor starts: nothing reads them yet
        restored = stats_file.load(config.stats_file, sup.scenario.name, sup.stats)
    dashboard = _dashboard(config, sup)  # before the workers start: it observes every race
    if dashboard is not None:
        stack.callback(dashboard.close)
    stack.callback(sup.close)  # closed by the service once it is serving (a no-op then)
    server = ZenohServer(zenoh_config, namespace)
    stack.callback(server.close)
    server.open()
    sup.start(wait_ready=120)
    service = daemon_service(sup, config.guidance, config.tracking)
    if dashboard is not None:
        service.observe(dashboard)
    server.start(service)
    # workers on other hosts join through <ns>/workers/<id>/... (metaplanner worker)
    remote = RemoteWorkerPool(server.session, namespace, sup, _worker_secret(config))
    stack.callback(remote.close)
    if config.stats_file is not None:  # saved last while the supervisor still runs
        stack.callback(stats_file.StatsSaver(sup, config.stats_file).close)
    endpoints = tuple(listen_endpoints(zenoh_config))
    return Daemon(config, sup, server, dashboard, endpoints, restored)


def _worker_secret(config: DaemonConfig) -> bytes | None:
    from metaplanner.adapters.zenoh.workers import read_secret

    return read_secret(config.worker_secret_file) if config.worker_secret_file else None


def _daemon_supervisor(config: DaemonConfig, scenario: str) -> Supervisor:
    """The daemon's supervisor. Ctrl-C in a terminal signals the whole process group: workers
    ignore SIGINT (race.worker), so only this process handles it and ends them in order."""
    from metaplanner.race.supervisor import SupervisorConfig

    return supervisor(
        SupervisorConfig(
            scenario,
            workers=config.workers,
            policy=config.policy,
            seed=config.seed,
            **({"arms": config.arms} if config.arms is not None else {}),
            max_queued=config.max_queued,
            max_deadline_ms=config.max_deadline_ms,
            reachability=config.reachability,
            restart_stale_s=config.restart_stale_s,
            worker_nice=config.worker_nice,
            share_cores=config.share_cores,
        )
    )


def _zenoh_config(config: DaemonConfig) -> zenoh.Config:
    from metaplanner.adapters.zenoh.server import make_config

    listen = list(config.listen) if config.listen is not None else None
    if config.zenoh_config is not None:
        return make_config(config_file=config.zenoh_config, listen=listen)
    return make_config(mode="peer", listen=listen or [DEFAULT_ENDPOINT])


def daemon_service(
    sup: Supervisor,
    guidance: GuidanceConfig | None = None,
    tracking: TrackingConfig | None = None,
) -> Service:
    """The service on `sup`: every API key, the guidance force under `guidance`, tracked
    obstacles under `tracking` (filterpy filters)."""
    from metaplanner.service.handlers import Service
    from metaplanner.service.observations import ObservationService

    service = Service(sup, guidance_config=guidance)
    ObservationService(service, tracks(tracking))
    return service


def tracks(config: TrackingConfig | None = None) -> Tracks:
    """The daemon's obstacle tracks: constant-velocity Kalman filters (adapters/filterpy)
    under the track timing of `config`."""
    from metaplanner.adapters.filterpy.tracker import ObstacleTracker

    return Tracks(ObstacleTracker(), config if config is not None else TrackingConfig())


def _dashboard(config: DaemonConfig, sup: Supervisor) -> Dashboard | None:
    """The Rerun dashboard, if asked for: it only observes the races and the service."""
    if config.rrd is None and config.rerun_connect is None and not config.rerun_spawn:
        return None
    from metaplanner.adapters.rerun.dashboard import Dashboard

    return Dashboard.for_supervisor(
        sup,
        save_path=config.rrd,
        connect_url=config.rerun_connect,
        spawn_viewer=config.rerun_spawn,
        world=world_for(sup.scenario),
    )


@contextmanager
def _daemon_scenario(config: DaemonConfig) -> Iterator[str]:
    """The scenario to serve: a name or file, or one written from the robot and scene files
    into a temporary directory that lives as long as the daemon (workers read it on respawn)."""
    if config.robot_file is None or config.scene_file is None:
        yield config.scenario
        return
    tmp = tempfile.mkdtemp(prefix="metaplanner-serve-")
    try:
        yield str(write_served_scenario(config.robot_file, config.scene_file, Path(tmp)))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


@dataclass(frozen=True)
class WorkerConfig:
    """What `metaplanner worker` runs: a worker on another host that joins a daemon through
    Zenoh. connect: the daemon's (or a router's) endpoint; id: the worker's (default: random);
    zenoh_config: a Zenoh JSON5 file for the session; secret_file: the daemon's shared worker
    secret (serve --worker-secret-file), without which the daemon gives no slot."""

    connect: str | None = None
    namespace: str = DEFAULT_NAMESPACE
    id: str | None = None
    zenoh_config: Path | None = None
    secret_file: Path | None = None


def run_worker(config: WorkerConfig, on_ready: Callable[[str], None]) -> None:
    """Join the daemon and run its jobs until interrupted; on_ready(worker id) once joined."""
    from metaplanner.adapters.zenoh.server import init_logging, make_config
    from metaplanner.adapters.zenoh.workers import run_remote_worker

    init_logging()
    zenoh_config = make_config(
        connect=[config.connect] if config.connect else None,
        config_file=config.zenoh_config,
    )
    from metaplanner.adapters.zenoh.workers import read_secret

    run_remote_worker(
        zenoh_config,
        config.namespace,
        config.id,
        on_ready=on_ready,
        environment=race_environment,
        secret=read_secret(config.secret_file) if config.secret_file else None,
    )


# -- the race: what the supervisor and its worker processes get from here ------------------------
def race_environment(name_or_path: str) -> RaceEnvironment:
    """The scenario, its collision world factory and the arms, for the supervisor and for each
    worker process (module level: spawned workers get it by reference)."""
    sc = scenario(name_or_path)
    return RaceEnvironment(sc, partial(world_for, sc), registry())


def supervisor(config: SupervisorConfig, worker_factory: WorkerFactory | None = None) -> Supervisor:
    """A supervisor wired to this root's environment (local worker processes by default), in
    a process whose decision kernels are loaded."""
    from metaplanner.policies.kernels import warm_up_once
    from metaplanner.race.supervisor import Supervisor

    warm_up_once()

    return Supervisor(config, race_environment, worker_factory)
