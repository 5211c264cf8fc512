"""Defaults of the benchmark commands, in one module that loads without numpy: the CLI
parser shows them in its help, and the benchmark functions take them as their defaults."""

from __future__ import annotations

# -- bench: arms over seeds --------------------------------------------------------------------

#: Arms when neither --planner nor the scenario's [bench] table names any.
FALLBACK_ARMS = ("RRT-vis", "RRT-cla")
#: Per-stage budget [ms] when neither --budget-ms nor the scenario's [bench] table sets one.
DEFAULT_BUDGET_MS = 5000.0
#: Runs per arm; the paper ran everything 20 times (section 4).
DEFAULT_RUNS = 20
#: Untimed warm-up runs per arm before the recorded ones (first-call costs: imports, caches).
DEFAULT_WARMUP = 1

# -- race-bench -------------------------------------------------------------------------------

#: The query streams (metaplanner/bench/streams.py); a stream's seed depends on its place here.
STREAMS = ("scenario", "random", "switching", "mixed", "reachable")

# -- bench-checks ------------------------------------------------------------------------------

#: Random states per scenario: enough for a free fraction to +-1 % and a rate to a few %.
CHECK_STATES = 2000
#: Motions per scenario (from free starts).
CHECK_MOTIONS = 200

# -- bench-repair ------------------------------------------------------------------------------

#: Roadmap vertices before the move.
REPAIR_VERTICES = 2000

# -- bench-scale -------------------------------------------------------------------------------

#: Counts of added spheres. The speed issue asked for 10 to 4,000; a scene holds at most
#: MAX_SCENE_OBSTACLES (2,000, the API's bound), so the last count is what fits beside the
#: largest built-in scene (scara-door-many: 400 obstacles).
SCALE_COUNTS = "10,100,1000,1500"
#: Arms solved at each count.
SCALE_ARMS = ("RRT-vis",)
#: Solves per arm and count.
SCALE_RUNS = 10
