"""Every tuned constant of the product, with the reason for its value (OMPL keeps its
MagicConstants in one file). Parameters a user sets per arm are declared in the arms' parameter
sets (planning/params.py); these are the values below them that nobody should have to look for.
"""

from __future__ import annotations

# -- model --------------------------------------------------------------------------------------
#: Limits of the one schema (model/schema.py) that every shape, pose, obstacle and mutation
#: from a client, a worker or a file decodes through, so that no number reaches numpy or libfcl
#: unchecked (issue 12 finding 1: a box of 1e308 or a position of 1e308 overflowed numpy and
#: then crashed libfcl with SIGSEGV).
#: Largest |coordinate| of a position or a mesh vertex [m]: the built-in worlds are a few
#: metres; 10 km leaves room for any site frame and keeps squares (1e8) and sums far from
#: overflow.
MAX_COORD_M = 1e4
#: Largest extent of a shape (radius, length, box side) [m]: the largest built-in obstacle is
#: 4.4 m; 1 km covers a building's floor slab and keeps libfcl's bounding volumes small.
MAX_SHAPE_EXTENT_M = 1e3
#: Smallest extent of a shape [m] (1 µm): below it a shape is no obstacle, and denormal radii
#: only make divisions by a radius overflow.
MIN_SHAPE_EXTENT_M = 1e-6
#: Largest |component| of a quaternion before normalisation, and its smallest norm: within
#: these the norm is computed without overflow or underflow, so normalising is exact enough.
MAX_QUAT_COMPONENT = 1e6
MIN_QUAT_NORM = 1e-6
#: Triangles per mesh (and at most three vertices per triangle): the largest built-in mesh
#: (door_panel.stl) has about 30,000; a 1 MiB API payload holds fewer than 40,000 anyway,
#: and the bound caps the memory and BVH build time a worker message can ask for.
MAX_MESH_TRIANGLES = 100_000
#: Obstacles in one scene: the built-in scenes have 2-4 plus up to MAX_TRACKS tracked ones;
#: every obstacle sits in every worker's replica and every check's broad phase, and a
#: 6,000-obstacle update took seconds to apply (issue 12 finding 6).
MAX_SCENE_OBSTACLES = 2_000
#: Mutations in one scene update: a clear and a full rebuild of the largest scene, with moves.
MAX_UPDATE_MUTATIONS = 2 * MAX_SCENE_OBSTACLES
#: Deepest nesting of arrays and objects accepted in a JSON payload, checked on the raw bytes
#: before decoding (finding 3: 1,000 levels made Python's json raise RecursionError and the
#: plan key lose its reply). The deepest valid message (a mesh in a list of upserts) has 5.
MAX_JSON_DEPTH = 32
#: Numbers written with a decimal exponent of +100 or more accepted in one payload, counted on
#: the raw bytes before decoding: msgspec parses each from 1e289 up in about 30 us with the GIL
#: held (its slow path), so 10,000 of them in a 250 kB payload stalled every client for 0.3 s.
#: No field of the API takes such a number; a few still get their field-named error.
MAX_HUGE_NUMBERS = 16

# -- planning: collision checks and motions ----------------------------------------------------
#: Certified path check (planning/certify.py): every robot point stays at least this far from
#: every obstacle along the whole motion of a replied or published path [m]. 10 µm is ten
#: times FCL's GJK distance tolerance (1e-6 m), so the proof survives the distance's own
#: error, and below the 0.014-0.023 mm grazing contacts the sampled check let through
#: (issue 12 finding 5), which it refuses.
CERTIFY_MARGIN_M = 1e-5
#: Clearance evaluations one path may cost before it is refused as too close to prove: a
#: path that needs more hugs an obstacle over a long stretch (a few thousand suffice for the
#: built-in scenes' paths).
CERTIFY_MAX_STATES = 50_000
#: A path's quick proof budget, in multiples of its dense states (certify.quick_budget): on
#: dfl-door-many the shortcut paths of 18 of 20 seeds (RRT-vis) were proved within 1.1-4.2x
#: theirs; the two that took 18x and 30x grazed a pillar for a stretch.
CERTIFY_QUICK_FACTOR = 8
#: The certified check starts from states this many joint resolutions apart (then bisects
#: only the pieces it cannot prove): far from obstacles one state per few resolutions proves
#: the motion, and every state costs exact distance queries near them.
CERTIFY_START_FACTOR = 0.25
#: Levels of the padded certified check (planning/certify.py): each checks the steps the
#: one before could not prove at a quarter of its step and pad; after 8 (steps down to
#: 1/16,384 of the first, micrometres on the built-in scenes) the pad is the margin itself
#: and a step still unproved comes within about the margin of an obstacle (refused).
CERTIFY_LEVELS = 8
#: States one batch of the padded certified check scans before it looks at its cancel flag
#: (a cancelled job's refused path scanned for hundreds of ms after its race was won).
CERTIFY_SCAN_CHUNK = 4096

#: Dense re-validation of every returned path: steps at resolution / DENSE_FACTOR, no SamPP
#: skipping. 2 halves the step of the planners' own checks, so a collision that SamPP's rule
#: steps over (it may skip states whose cost stays below the minimum cost) is still found.
DENSE_FACTOR = 2.0
#: Triangles per leaf of a mesh's bounding-box tree: at 4, a leaf test (a few exact triangle
#: tests) costs about as much as descending one more level, and the tree stays at ~T/2 nodes.
MESH_LEAF_TRIANGLES = 4
#: Obstacles per leaf of the scene's tree (obstacle tests are cheaper than node tests).
SCENE_LEAF_OBSTACLES = 2
#: A mesh's unsigned distance field (for sphere obstacles: one lookup clears a sphere farther
#: than the cell's half diagonal from the surface, or proves it touching): cells per longest
#: extent (a 1.1 m door panel: 1.15 cm cells, so spheres 1 cm clear of the panel skip its
#: tree) and the margin around the mesh's box, as a fraction of that extent (covers the
#: centres of spheres up to ~0.2 m radius near the panel). Cells are computed on first use.
MESH_FIELD_CELLS = 96
MESH_FIELD_MARGIN = 0.2
#: Mesh hierarchies kept per process, by content hash (a 30k-triangle mesh: ~2 MB, ~50 ms).
MESH_CACHE_SIZE = 32

# -- planning: solving and post-processing -----------------------------------------------------

#: Paths rejected by the dense re-check before a solve gives up. Each retry is a new random
#: tree, or a roadmap query without the edges that failed; a rejection is rare (SamPP's rule
#: must have skipped a colliding state), so eight in a row means the arm cannot do better.
MAX_REJECTIONS = 8
#: Random shortcut attempts per path vertex, and at most this many in all: enough to take a
#: 40-vertex RRT path to a handful of vertices, bounded so a long path costs milliseconds.
SHORTCUT_ROUNDS_PER_VERTEX = 3
SHORTCUT_MAX_ROUNDS = 120
#: The greedy pass joins each vertex to the furthest of the next this many that it sees.
SHORTCUT_LOOKAHEAD = 8
#: Consecutive path states closer than this (per joint) are one state.
SAME_STATE_TOL = 1e-12

# -- planning: RRT ------------------------------------------------------------------------------

#: Nodes each tree's arrays hold before they double (a door solve needs tens to hundreds).
RRT_INITIAL_NODES = 4096
#: State checks per slice of the compiled growth loop; the stop is polled between slices, so
#: this bounds how late a cancel or a deadline is seen: at ~2-20 us a state, 0.5-5 ms.
RRT_SLICE_STATES = 256
#: Samples drawn per call to the random generator (one call per sample costs ~1 us each).
RRT_SAMPLE_BATCH = 256

# -- planning: PRM roadmap ----------------------------------------------------------------------

#: Samples drawn and validated per batched validity call while building. Fixed, so equal
#: seeds give equal maps; small enough that a cancelled background build stops within a few
#: milliseconds (the stop is polled between batches).
PRM_SAMPLE_BATCH = 16
#: Vertices added since the last KD-tree build that are searched by brute force; the tree is
#: rebuilt when this tail exceeds max(PRM_KD_TAIL, tree size / 8) (amortised O(n log n)).
PRM_KD_TAIL = 128
#: The tree is also rebuilt when more than max(PRM_KD_DEAD, tree size / 4) of its rows point
#: at deleted vertices (each query asks the tree for that many extra neighbours).
PRM_KD_DEAD = 32
#: Weighted-L1 distances at or below this are the same state: no motion check, no edge.
PRM_SAME_STATE = 1e-12
#: The query's Dijkstra first explores only costs up to this factor times the start-goal
#: distance (roadmap paths are rarely longer), then doubles the bound PRM_SEARCH_WIDENINGS
#: times, then searches without one.
PRM_SEARCH_SLACK = 1.3
PRM_SEARCH_WIDENINGS = 3
#: Paths a query tries over edges a scene change left unknown, when the checked part of the
#: map cannot connect start and goal (each try checks the unknown edges of its path in one
#: batch; the next avoids the blocked ones).
PRM_LAZY_ROUNDS = 8
#: Edges re-checked per batched motion call during a repair, at most (the stop is polled
#: between batches); each batch is sized from the last one's time to take about
#: PRM_RECHECK_BATCH_MS, starting from PRM_RECHECK_FIRST edges: a fixed 128 edges of
#: vishard10's arm (long edges of a 10-joint arm, many states each) took up to 22 ms, and a
#: query sent to the map's core after a scene change waited that long behind the cancel.
PRM_RECHECK_BATCH = 128
PRM_RECHECK_FIRST = 4
PRM_RECHECK_BATCH_MS = 1.0
#: Initial-state pairs checked per batched motion call while connecting the initial states.
PRM_CONNECT_BATCH = 64
#: Factor on the measured displacement bound L of a repair (how far any robot point moves
#: per unit of weighted-L1 motion): L is measured on 64 random configurations, not bounded
#: analytically, so twice the worst seen keeps margin for the unseen ones.
PRM_REPAIR_SAFETY = 2.0

# -- race: supervisor, slots and workers ---------------------------------------------------------
#: Single-query arms the daemon races by default: the paper's four RRTs (SamPP Fig. 9: RRT-vis
#: and RRT-cla together are reliable on broad and narrow doors alike; the bidirectional forms win
#: on open scenes). Adding an arm to the default portfolio is one entry here.
RACE_DEFAULT_ARMS: tuple[str, ...] = ("RRT-vis", "RRT-cla", "BiRRT-vis", "BiRRT-cla")
#: The background roadmap arm (the paper's PRM with the visibility heuristic, SamPP 4.5).
RACE_DEFAULT_ROADMAP_ARM = "PRM-vis"
#: Budget of one background roadmap job [ms]: long enough that a job's fixed cost (a message
#: each way, the roadmap report) is small beside it; a race cancels it anyway when it needs the
#: core, so its length does not delay queries.
ROADMAP_GROW_CHUNK_MS = 250.0
#: Idle cores grow the roadmap only once no query has come for this long [s]: a client that
#: asks again right after its reply (a haptic loop, a benchmark) would otherwise find slot 0
#: in a growth job that its race must first cancel. The clock looks every SUPERVISOR_TICK_S.
ROADMAP_IDLE_DELAY_S = 0.02
#: Samples per background growth job once the roadmap is built: a few hundred milliseconds of
#: work on the paper's scenes, so the map keeps its size in step with the tuner's changes.
ROADMAP_GROW_SAMPLES = 64
#: Background growth stops at this many vertices: beyond it queries get slower (neighbour
#: search, graph search) faster than they get more reliable on the paper's scenes.
ROADMAP_MAX_VERTICES = 3_000
#: Queries a built roadmap is expected to serve (race/roadmap_outlook.py): it outlives scene
#: changes, and a daemon runs for thousands of queries.
ROADMAP_HORIZON_QUERIES = 256
#: Weight of the newest period in the roadmap outlook's moving averages (growth that readied
#: the map, queries per scene version; race/roadmap_outlook.py).
ROADMAP_OUTLOOK_WEIGHT = 0.3
#: Ranges the PRM tuner may move the roadmap's parameters in: initial states and neighbours
#: as the paper's tables use them (tens to thousands of states, 3-30 neighbours); the
#: connection distance within a factor of its configured value each way.
TUNER_INITIAL_STATES_RANGE = (20, 5000)
TUNER_MAX_CONN_NUMB_RANGE = (3, 30)
#: Vertices a query tries to attach start and goal to: from a few to the size of a small map
#: (every attempt is one motion check, so even the top costs milliseconds, not seconds).
TUNER_QUERY_CONN_NUMB_RANGE = (5, 500)
TUNER_CONN_DIST_FACTOR = 4.0
#: The roadmap's target size (vertices a ready map grows to in race time, on cores its failed
#: queries freed): from below any built map (no such growth until queries fail to connect)
#: to the background's size limit.
TUNER_TARGET_VERTICES_RANGE = (10, ROADMAP_MAX_VERTICES)
#: Roadmap queries in `stats`' recent connection rate (prm_queries.recent): the rate the
#: tuner has reached, beside the counts since its first change.
TUNER_RECENT_QUERIES = 20
#: A race whose jobs all failed early runs another round only if this much of its deadline is
#: left [s]: below it a round could not even be dispatched and answered in time.
RACE_MIN_ROUND_S = 0.002
#: A scene change restarts the running race's round on the new scene once that round has run
#: this long [s] on an older one, and the n-th restart of one race waits 2^n times as long:
#: a race never plans for long against a scene that has gone (a track first seen with the
#: margin of its unknown speed, an obstacle that moved out of the way), and a scene that
#: changes many times a second costs a race at most about half its time. 0.25 s: a track's
#: refresh (TRACK_REFRESH_S) plus a margin; most races on the built-in scenes end sooner.
RACE_STALE_RESTART_S = 0.25
#: Unreachable queries (race/reachability.py): a race that has gone this long without a path
#: starts the labelling of its scene's grid at resolution; most queries are solved sooner, so
#: a scene that changes many times a second costs no grid while its queries are solved.
REACH_AFTER_MS = 50.0
#: The largest grid labelled (states): the 2-DOF doors have 3,000-50,000; at a few
#: microseconds per state 200,000 take well under a second on the supervisor's own thread.
REACH_MAX_STATES = 200_000
#: Allocation requests the races keep (one per distinct cores, deadline, roadmap readiness
#: and statistics context): per-query deadlines and scene configurations must not grow it.
RACE_MAX_REQUESTS = 1000
#: At most this many jobs per race are sent to cores whose job ended early (work-conserving
#: races): enough to keep both cores busy through a run of quick failures (an arm that gives
#: up, a roadmap that cannot connect), few enough that an arm failing at once on every seed
#: cannot spin a core through thousands of jobs of one query.
RACE_MAX_REFILLS = 32
#: Smallest budget a job is sent with [ms] (a round started just before the deadline).
RACE_MIN_JOB_BUDGET_MS = 1.0
#: How many recent races the latency figures (cancel latency, overhead) are kept for.
RACE_LATENCY_WINDOW = 10_000
#: The supervisor looks at least this often [s] for respawns due and idle roadmap work (race
#: deadlines wake it on time regardless).
SUPERVISOR_TICK_S = 0.05
#: Interpreter switch interval in the supervisor's process [s]: a thread of the race's hot path
#: (a pipe reader with a result, a Zenoh callback with a query) that finds the GIL held by
#: another thread (the decisions thread, the dashboard, a stats query) waits at most about this
#: long for it; the default 0.005 s would cost a race up to 5 ms per hand-over.
SUPERVISOR_SWITCH_INTERVAL_S = 0.0002
#: A policy whose decision costs more than this [ms] decides ahead, on its own thread
#: (race/decisions.py): fixed, round-robin and rrt+prm take microseconds; adaptive takes several
#: milliseconds, more than an easy race.
DECISION_INLINE_MAX_MS = 0.3
#: ... judged on the cheapest of this many inline decisions (a pause of the process only ever
#: makes one look dearer).
DECISION_COST_SAMPLES = 5
#: After drawing decisions for t seconds, the decisions thread waits this many times t before
#: the next: at most 1 / (1 + factor) of a core (9 %) goes to deciding ahead, the rest stays
#: with the workers on a machine with as many cores as workers. At 3 (25 %) an adaptive
#: decision (about 3 ms of Python) ran beside most races of a closed loop, on a worker's core,
#: at the daemon's priority; race-bench --runs 3, adaptive, pooled p95 at 3 / 10 / 10 / 3 in
#: turn: dfl-door-narrow random 4.7 / 4.0 / 4.4 / 5.6 ms, switching 7.3 / 5.0 / 6.6 / 8.1,
#: scara-door switching 10.2 / 10.2 / 10.4 / 12.5, scara-door-many switching 32.3 / 25.8 /
#: 36.4 / 37.3, vishard10-two-walls random 15.1 / 23.6 / 16.9 / 24.1, switching 19.4 / 12.4 /
#: 19.2 / 22.0. At 30 the decisions lagged too far behind a switching stream (dfl-door-narrow
#: switching 5.5 / 6.9 / 7.0 / 8.4 at 3 / 30 / 3 / 30).
DECISION_PAUSE_FACTOR = 10.0
#: A request (policy, cores, deadline, roadmap readiness) that no race has asked for in this
#: long [s] gets no more decisions drawn ahead.
DECISION_KEEP_S = 30.0
#: Decisions drawn ahead whose cost `stats` and race-bench report (the latest this many).
DECISION_COST_WINDOW = 1000
#: Respawn backoff of a worker that dies while starting [s]: first wait, doubling per death in
#: a row, capped, so a broken setup (a missing mesh file) neither spins nor waits for minutes.
RESPAWN_BACKOFF_FIRST_S = 0.2
RESPAWN_BACKOFF_MAX_S = 5.0
#: Interpreter switch interval inside workers [s]: bounds how long the listener thread waits
#: for the GIL to trip a running job's cancel token (library notes: about 1 ms cancel latency
#: at 0.0002 s against about 10 ms at the default 0.005 s).
WORKER_SWITCH_INTERVAL_S = 0.0002
#: Niceness added to local worker processes: they plan at 100 % of every core, while the
#: supervisor must wake at each race's deadline, hand out the next job and reply; on a machine
#: with no spare core (2 cores, 2 workers, clients beside them) the scheduler's fair share
#: otherwise lets a deadline's reply wait behind the workers' time slices. Applied once a
#: worker is ready: a respawn at the lower priority took seconds under load, and the soak's
#: fault injector killed many respawns before they were up (the slot then backs off).
WORKER_NICE = 5
#: A plan the supervisor has not answered this long after its deadline [s] is answered
#: `timeout` by the service's watchdog (service/watchdog.py): a client waits at most its
#: deadline plus this (and the transport), even while the supervisor's thread is held.
PLAN_REPLY_GRACE_S = 0.05
#: How long closing waits for a worker process to end after "shutdown" before it is
#: terminated, then killed [s].
WORKER_CLOSE_TIMEOUT_S = 3.0
#: What the supervisor may have queued for a worker that does not read its pipe (stopped, or
#: stuck in a long native call) [bytes]: beyond it the worker is killed and respawned. The
#: supervisor never blocks on a worker's pipe (a SIGSTOPped worker held it 2.5 s while a mesh
#: upsert waited for the pipe to drain, and every client's reply with it).
WORKER_BACKLOG_MAX_BYTES = 64 << 20
#: Limits of the worker wire (race/wire.py), so that no number from a remote peer reaches numpy,
#: FCL or a deadline unchecked: joint values and positions (rad or m) far beyond any robot, a
#: robot's joint count, a path's states, a job's budget (a day), strings.
WIRE_MAX_ABS_VALUE = 1e6
WIRE_MAX_DOF = 64
WIRE_MAX_PATH_STATES = 1_000_000
WIRE_MAX_BUDGET_MS = 86_400_000.0
WIRE_MAX_TEXT = 10_000
#: Plan requests that may wait for the cores at once (issue 12, fairness and shedding): beyond
#: this a new one is answered `busy` at once. A waiting query's deadline runs from its arrival,
#: so a longer queue than the cores can serve within deadlines would only time out later; 64
#: lets dozens of clients queue one query each, and keeps the waiting room's memory small.
RACE_MAX_QUEUED = 64
#: Longest deadline a plan request may ask for unless the operator sets another cap
#: (`serve --max-deadline-ms`) [ms]: a minute covers the slowest built-in scenario's hardest
#: query many times over; the schema's MAX_DEADLINE_MS stays the absolute bound.
RACE_MAX_DEADLINE_MS = 60_000.0
#: `serve --stats-file`: the statistics are saved this often while serving, and at shutdown
#: (a crash loses at most this much of what was learned) [s]
STATS_SAVE_INTERVAL_S = 60.0
#: the largest statistics file read (64 contexts of six arms at 512 samples each is ~10 MB)
STATS_FILE_MAX_BYTES = 64 * 2**20
#: A waiting query preempts the running race only if its deadline is earlier by more than this
#: [s]: queries that arrive in deadline order (many clients with one deadline) never preempt,
#: so the cores are not thrashed by cancels that gain nothing.
RACE_PREEMPT_MIN_GAIN_S = 0.05
#: Distinct policy strings whose policy objects (and statistics views) a supervisor keeps: a
#: client naming a new policy per query must not grow memory; the least recently used goes.
RACE_MAX_POLICIES = 32
#: Remote worker slots a supervisor keeps at most: a peer that joins and leaves over and over
#: reuses the slots of workers that left instead of growing the slot list.
RACE_MAX_REMOTE_SLOTS = 64
#: Worker deaths the supervisor remembers (the latest; the respawn counter counts them all).
RACE_MAX_WORKER_DEATHS = 100
#: Shortest accepted shared secret of remote workers [bytes]: 16 random bytes (32 hex
#: characters) cannot be guessed; a short password could be, offline, from one challenge and
#: its proof seen on the network.
WORKER_SECRET_MIN_BYTES = 16
#: How long the supervisor waits for a joining remote worker's proof of the secret [s]: a
#: worker on the LAN answers in milliseconds; one that does not answer gets no slot.
WORKER_CHALLENGE_TIMEOUT_S = 5.0

# -- service: the API ---------------------------------------------------------------------------

#: The scenario `metaplanner serve` serves unless told otherwise: the smallest built-in one, so
#: a first start is ready in seconds.
DEFAULT_SCENARIO = "planar-2link-spheres"
#: The daemon's Zenoh endpoint unless told otherwise: loopback only (an unconfigured Zenoh peer
#: would listen on every interface); a Zenoh config file is the way to open it further.
DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
#: Key prefix of the API unless told otherwise (the README's API section).
DEFAULT_NAMESPACE = "metaplanner"
#: API version carried as "api" in every message the daemon sends (and accepted in requests).
#: Bumped only when a message changes incompatibly, so old clients get a clear refusal.
API_VERSION = 1
#: Largest accepted payload [bytes] (1 MiB): a scene update with a few meshes of some thousand
#: triangles fits; anything larger is refused unread so one client cannot make the daemon parse
#: megabytes on the Zenoh callback thread.
MAX_PAYLOAD_BYTES = 1 << 20
#: Longest accepted request / trigger / obstacle id [characters]: ids are echoed in replies,
#: stats and logs, so a bound keeps one request from bloating every later stats reply.
MAX_ID_CHARS = 256
#: Longest accepted planning deadline [ms] (10 minutes): longer than any useful door motion
#: plan, short enough that a forgotten request cannot hold a core for hours.
MAX_DEADLINE_MS = 600_000.0
#: Deadline of a plan request that gives none [ms]: the README's documented default; a query
#: that needs longer says so, and a short default keeps a careless client from holding cores.
DEFAULT_DEADLINE_MS = 1000.0
#: Deadline of a trigger that gives none [ms]: the door controller replans continuously, so a
#: trigger that misses is soon superseded by the next one.
DEFAULT_TRIGGER_DEADLINE_MS = 1000.0
#: Longest configuration vector accepted before the robot's own dimension check: bounds the
#: work of validation (the largest robot shipped has 10 joints, a movable base adds six).
MAX_DOF = 64
#: Plan / scene / stats requests waiting for their reply before new ones are refused: a flood
#: gets `busy` replies instead of growing memory without bound.
MAX_OPEN_REQUESTS = 1000
#: Entries kept in the stats' recent_errors: enough to see a pattern, small enough for a reply.
RECENT_ERRORS = 20
#: Added by the client to a plan's deadline for the reply's network and queueing time [s]:
#: generous, since a plan queued behind others on two cores waits for their deadlines too.
#: Also the client's timeout of scene / stats / update queries.
PLAN_TIMEOUT_MARGIN_S = 10.0
#: How long the CLI's client commands wait for the daemon's liveliness token [s]: a local daemon
#: answers in milliseconds; a few seconds cover a peer that is still connecting.
CONNECT_TIMEOUT_S = 5.0

# -- guidance: tracked obstacles, haptic guidance, scripted scenarios (issue 11) ----------------
#: Largest accepted extent (radius, length, box side) of an observed obstacle's shape [m], and
#: the largest inflation margin a track may get: an obstacle larger than this is not an
#: obstacle a door meets, and the bound keeps every number handed to FCL small.
MAX_EXTENT_M = 100.0
#: Largest accepted observation sigma [m]: beyond 10 m an observation says nothing about where
#: an obstacle near a door is.
MAX_SIGMA_M = 10.0
#: Largest accepted |stamp| [s]: covers Unix time (1.7e9 s) with a wide margin, and keeps
#: intervals between stamps finite and representable.
MAX_STAMP_S = 1e11
#: Observations per `<ns>/observations` message: 1000 obstacles at 1 MiB is about 1 kB each.
MAX_OBSERVATIONS = 1000
#: Tracks held at once (the crowd scenario has 50; each track is one obstacle in every
#: worker's scene).
MAX_TRACKS = 256
#: Prediction horizon [s]: the scene holds a track at its pose predicted this far ahead,
#: inflated by the distance it travels in this time, so the obstacle stays covered from the
#: placement until two horizons later (0.5 s). 0.25 s is five times the latency target
#: (50 ms) and 2.5 periods of a 10 Hz camera; a longer horizon inflates more, a shorter one
#: makes the scene (and every replica, re-check and roadmap repair) change more often.
TRACK_HORIZON_S = 0.25
#: Inflation by this many standard deviations of the predicted position (3 sigma: a normal
#: variable is inside with probability 0.997 per axis).
TRACK_SIGMAS = 3.0
#: A track not observed for this long is removed from the scene [s]: five periods of a 5 Hz
#: sensor without a sighting mean the obstacle left (or the sensor lost it).
TRACK_EXPIRE_S = 1.0
#: A track not placed for this long is placed again from its prediction [s] (observations
#: missing or all inside the current placement): a placement covers two horizons (0.5 s), so
#: placing every 0.2 s leaves 0.3 s for the re-check and a replan to land.
TRACK_REFRESH_S = 0.2
#: Default bound on the guidance force [N] (SamPP section 5: cues the user, does not move the
#: door).
GUIDANCE_MAX_FORCE_N = 2.0
#: `metaplanner play` waits at most this long [s, wall] before the door moves for the daemon
#: to place the tracks of the first sightings (its sensor warm-up): seconds on a loaded
#: machine, far less than any script.
SENSOR_WARM_UP_S = 10.0

# -- the API client ----------------------------------------------------------------------------
#: A query that reached no queryable while the daemon's token is visible is asked again
#: (adapters/zenoh/server.py ZenohClientTransport): first after this pause [s], doubling up to
#: QUERY_RETRY_MAX_S, within the query's timeout. Routes are learned within milliseconds.
QUERY_RETRY_FIRST_S = 0.02
QUERY_RETRY_MAX_S = 0.5
#: How long the client looks for the daemon's liveliness token before it gives up [s].
QUERY_ALIVE_CHECK_S = 0.25
#: Query-aware statistics (race/contexts.py; the shrinkage is policies.base's
#: CONTEXT_PRIOR_SAMPLES).
#: Obstacle positions [m] and quaternion components are rounded to these steps for the scene
#: configuration's signature: a pillar moved by a few millimetres (a track's noise) keeps its
#: statistics, one moved by a door's width is a new configuration, and one moved back finds
#: its old statistics again.
CONTEXT_POSITION_STEP_M = 0.05
CONTEXT_QUATERNION_STEP = 0.05
