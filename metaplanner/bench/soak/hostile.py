"""Hostile messages for every API key, from a seeded generator (the same seed, the same
messages): wrong types, huge numbers, NaN strings and literals, deep nesting, oversized
payloads, unknown keys, bytes that are not UTF-8, truncated JSON, and well-formed messages
with one field made hostile. What a hostile client would send; the daemon must answer every
query with exactly one structured reply and survive every put.

Scene updates that could be applied (well-formed, with a fresh `fz` id) are flagged so that
the soak sends them as queries through its scene writer (it must know the scene each path is
labelled with) and removes the obstacle again at once: a hostile client may add an absurd
obstacle, and the daemon must survive it, but the load's paths stay meaningful. A `clear` is
never sent (it would wipe the scenario, and every later path check with it)."""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from typing import Any

#: Keys that answer (a query) and keys that only listen (a put).
QUERY_KEYS = ("plan", "scene", "stats", "scene/update", "guidance")
PUT_KEYS = ("scene/update", "trigger", "observations")
#: Share of scene updates that are well-formed upserts (the rest are malformed): each such
#: obstacle stays in the scene for the round trip of its removal, and one that engulfs the
#: workspace fails every plan meanwhile, so a larger share would starve the load of paths.
APPLICABLE_SHARE = 0.1
#: Oversized payloads: above the daemon's 1 MiB bound, and one of 2 MiB.
OVERSIZED = (1_100_000, 2_100_000)

_HUGE = (1e308, -1e308, 1e300, 1.7976931348623157e308, 2**64, -(2**63), 1e-320, 0.0, -0.0)
_WRONG = ("x", "", [], {}, None, True, [[1]], {"a": 1}, "NaN", "Infinity", "-inf", "1e999")


@dataclass(frozen=True)
class Message:
    key: str
    query: bool
    payload: bytes
    applies: bool = False  # a well-formed scene update that may be applied (scene writer)
    fz_id: str = ""  # the obstacle it would add (removed right after)


class Hostile:
    """dof: the served robot's joint count (well-formed configurations to mutate). extreme:
    also the two kinds that need the edge validation of issue 12 item 1 (absurd magnitudes,
    1e300 and up, in well-formed obstacles that would be applied; nesting of 1,000 levels and
    more, beyond Python's recursion limit); without it obstacles stay within 1e4 m and nesting
    within 500 levels, everything else is the same."""

    def __init__(self, seed: int, dof: int, extreme: bool = True) -> None:
        self.rng = random.Random(seed)
        self.dof = dof
        self.extreme = extreme
        self._n = 0

    def message(self) -> Message:
        r = self.rng
        self._n += 1
        query = r.random() < 0.6
        key = r.choice(QUERY_KEYS if query else PUT_KEYS)
        kind = r.random()
        if kind < 0.06:
            return Message(key, query, self._oversized())
        if kind < 0.14:
            return Message(key, query, self._nested())
        if kind < 0.20:
            return Message(key, query, self._garbage())
        if key == "scene/update" and query and r.random() < APPLICABLE_SHARE:
            return self._obstacle()  # as a query only: the writer must see it applied
        doc = self._document(key)
        self._mutate(doc)
        text = _dumps(doc)
        if r.random() < 0.15:  # NaN / Infinity literals where a number was
            text = text.replace("1e+308", r.choice(["NaN", "Infinity", "-Infinity", "1e999"]))
        return Message(key, query, text.encode())

    # -- well-formed documents, then one field made hostile -----------------------------------
    def _config(self) -> list[float]:
        return [self.rng.uniform(-3.0, 3.0) for _ in range(self.dof)]

    def _document(self, key: str) -> dict[str, Any]:
        r = self.rng
        if key == "plan":
            return {
                "start": self._config(),
                "goal": self._config(),
                "deadline_ms": r.choice([1, 50, 200, 1000]),
                "id": f"fz{self._n}",
            }
        if key == "trigger":
            return {"start": self._config(), "goal": self._config(), "id": f"fz{self._n}"}
        if key == "guidance":
            return {"q": self._config()}
        if key == "observations":
            return {
                "observations": [
                    {
                        "id": f"fzo{self._n}",
                        "position": [r.uniform(-1, 1) for _ in range(3)],
                        "sigma": r.choice([0.0, -1.0, 1e308, 0.01]),
                        "stamp": r.choice([1e308, -1e308, 0.0]),
                    }
                ]
            }
        if key == "scene/update":
            return {"op": r.choice(["move", "remove", "upsert"]), "id": f"nosuch{self._n}"}
        return {}  # scene, stats

    def _mutate(self, doc: dict[str, Any]) -> None:
        r = self.rng
        choice = r.random()
        if choice < 0.3 or not doc:
            doc[r.choice(["speed", "__proto__", "a" * 300, "api", "id"])] = r.choice(
                [*_WRONG, *_HUGE]
            )
        elif choice < 0.7:
            field = r.choice(sorted(doc))
            doc[field] = r.choice([*_WRONG, *_HUGE, [r.choice(_HUGE)] * self.dof])
        else:
            field = r.choice(sorted(doc))
            v = doc[field]
            if isinstance(v, list) and v:
                v[r.randrange(len(v))] = r.choice([*_HUGE, *_WRONG])
            else:
                doc[field] = [r.choice(_HUGE)] * r.choice([0, 1, self.dof + 1, 10_000])

    # -- scene updates that may be applied --------------------------------------------------
    def _obstacle(self) -> Message:
        r = self.rng
        big = (1e308, -1e308, 1e300) if self.extreme else (1e4, -1e4, 9999.0)
        size = [r.choice([*big, 0.01, 1e-9, 5.0]) for _ in range(3)]
        shape = r.choice(
            [
                {"kind": "sphere", "radius": r.choice([abs(big[2]), 1e-12, 0.02, 1e4])},
                {"kind": "box", "size": [abs(v) for v in size]},
                {"kind": "cylinder", "radius": 0.02, "length": r.choice([abs(big[0]), 0.1])},
                {
                    "kind": "mesh",
                    "vertices": [[0, 0, 0], [big[0], 0, 0], [0, 1, 0]],
                    "faces": [[0, 1, 2]],
                },
            ]
        )
        position = [r.choice([*big, 50.0, 40.0]) for _ in range(3)]
        tiny = 1e-200 if self.extreme else 1e-3
        quaternion = r.choice([[1, 0, 0, 0], [tiny, 0, 0, 0], [big[2], big[2], 0, 0]])
        fz = f"fz{self._n}"
        doc = {"op": "upsert", "id": fz, "shape": shape, "pose": {"position": position}}
        if r.random() < 0.5:
            doc["pose"]["quaternion"] = quaternion
        payload = json.dumps([doc] if r.random() < 0.5 else doc).encode()
        return Message("scene/update", True, payload, applies=True, fz_id=fz)

    # -- payloads that are not documents ----------------------------------------------------
    def _oversized(self) -> bytes:
        n = self.rng.choice(OVERSIZED)
        if self.rng.random() < 0.5:
            return b'{"id": "' + b"x" * n + b'"}'
        return b"[" + b"1," * (n // 2) + b"1]"

    def _nested(self) -> bytes:
        depth = self.rng.choice([64, 500, 1000, 5000, 20_000] if self.extreme else [64, 200, 500])
        opener, closer = self.rng.choice([(b"[", b"]"), (b'{"a":', b"}")])
        return opener * depth + b"1" + closer * depth

    def _garbage(self) -> bytes:
        r = self.rng
        return r.choice(
            [
                b"",
                b"\xff\xfe\x00garbage",
                bytes(r.randrange(256) for _ in range(r.randrange(1, 200))),
                b'{"start": [0, 0], "goal": ',
                b"null",
                b"123",
                b'"just a string"',
                b"[]",
            ]
        )


def _dumps(obj: Any) -> str:
    """json.dumps(obj, allow_nan=True), with a long list of one repeated value encoded once:
    the C encoder takes about 40 us per 1.8e308, so a 10,000-long list of them held the
    soak's GIL for up to half a second and stalled its own plan clients (their replies then
    counted late)."""
    if isinstance(obj, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))}: {_dumps(v)}" for k, v in obj.items()) + "}"
    if isinstance(obj, list) and len(obj) > 16 and all(x is obj[0] for x in obj):
        return "[" + ", ".join([_dumps(obj[0])] * len(obj)) + "]"
    if isinstance(obj, list):
        return "[" + ", ".join(_dumps(x) for x in obj) + "]"
    return json.dumps(obj, allow_nan=True)
