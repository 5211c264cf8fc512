"""The soak's one table (its figures are run.py's summary)."""

from __future__ import annotations

from typing import Any

_ROWS = [
    ("messages tried", "messages_tried"),
    ("replies (one per query)", "replies"),
    ("lost", "lost"),
    ("duplicates", "duplicates"),
    ("late (> deadline + 100 ms)", "late"),
    ("  late already in the daemon", "late_in_daemon"),
    ("not JSON API replies", "unstructured"),
    ("no reply, daemon down (restart)", "refused_while_down"),
    ("no reply, client reconnecting", "not_connected"),
    ("worker faults survived", "crashes_survived"),
    ("  SIGKILL / SIGSTOP", None),
    ("respawns", "respawns"),
    ("daemon crashes", "daemon_crashes"),
    ("paths checked", "paths_checked"),
    ("  unverifiable", "paths_unverifiable"),
    ("colliding paths", "colliding_paths"),
    ("check per path [ms]", "check_ms_per_path"),
    ("plans under load (solved)", None),
    ("plan p50 / p99 under load [ms]", None),
    ("knee [offered plans/s]", None),
    ("RSS warm / end [MB]", None),
    ("daemon alive", "daemon_alive"),
]


def format_soak(doc: dict[str, Any]) -> str:
    derived = {
        "  SIGKILL / SIGSTOP": f"{doc['worker_kills']} / {doc['worker_stops']}",
        "plans under load (solved)": f"{doc['plans_under_load']} ({doc['solved_under_load']})",
        "plan p50 / p99 under load [ms]": f"{doc['p50_ms_under_load']} / {doc['p99_ms_under_load']}",
        "knee [offered plans/s]": _knee(doc),
        "RSS warm / end [MB]": f"{doc['rss_mb']['warm']} / {doc['rss_mb']['end']}",
    }
    kinds = "all hostile kinds" if doc["extreme"] else "without the extreme kinds"
    lines = [f"soak: {doc['scenario']}, {doc['minutes']:g} min, seed {doc['seed']}, {kinds}"]
    width = max(len(label) for label, _ in _ROWS)
    for label, key in _ROWS:
        value = derived[label] if key is None else doc[key]
        lines.append(f"  {label:<{width}}  {value}")
    ramp = ", ".join(
        f"{s['offered_per_s']:g}/s: {s['p99_ms']:.0f} (n={s['plans']})" for s in doc["ramp"]
    )
    lines.append(f"  {'ramp p99 [ms]':<{width}}  {ramp or '-'}")
    lines.append(f"  {'verdict':<{width}}  {'FAIL' if failed(doc) else 'ok'}")
    return "\n".join(lines)


def _knee(doc: dict[str, Any]) -> str:
    if doc["knee_plans_per_s"] is not None:
        return f"{doc['knee_plans_per_s']:g}"
    top = doc["ramp"][-1]["offered_per_s"] if doc["ramp"] else 0
    return f"not reached (p99 within the deadline up to {top:g}/s)"


def failed(doc: dict[str, Any]) -> bool:
    """The soak's verdict: anything lost, duplicated, colliding, or a dead daemon."""
    return bool(
        doc["lost"] or doc["duplicates"] or doc["colliding_paths"] or not doc["daemon_alive"]
    )
