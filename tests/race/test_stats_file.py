"""The statistics file (`serve --stats-file`): what is saved is what is restored, and a file
that is not one of ours, or is another scenario's, is refused with its name and reason and
changes nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from metaplanner.policies.statistics import TimeToSolutionStats
from metaplanner.race import stats_file


def _learned() -> TimeToSolutionStats:
    rng = np.random.default_rng(3)
    st = TimeToSolutionStats()
    for _ in range(50):
        for arm in ("RRT-vis", "BiRRT-vis"):
            t = float(rng.exponential(8.0))
            for ctx in ("door", "door@1f/blocked"):
                st.record(arm, ctx, min(t, 40.0), t > 40.0)
    return st


def test_a_saved_file_restores_the_same_statistics(tmp_path):
    path = tmp_path / "stats.json"
    before = _learned()
    stats_file.save(path, "door", before.export())
    after = TimeToSolutionStats()
    assert stats_file.load(path, "door", after) == 200
    assert after.snapshot() == before.snapshot()
    assert not list(tmp_path.glob(".*tmp"))  # the temporary file was renamed
    doc = json.loads(path.read_text())
    assert doc["format"] == "metaplanner-stats" and doc["scenario"] == "door"


def test_no_file_yet_is_a_cold_start(tmp_path):
    st = TimeToSolutionStats()
    assert stats_file.load(tmp_path / "absent.json", "door", st) is None
    assert st.keys() == []
    with pytest.raises(ValueError, match="no directory"):
        stats_file.load(tmp_path / "nowhere" / "stats.json", "door", st)


def _edited(doc: dict, edit) -> dict:
    doc = json.loads(json.dumps(doc))
    edit(doc)
    return doc


@pytest.mark.parametrize(
    ("edit", "error"),
    [
        (lambda d: d.update(scenario="arm"), "statistics of scenario 'arm', not 'door'"),
        (lambda d: d.update(format="other"), "not a metaplanner statistics file"),
        (lambda d: d.update(extra=1), "not a metaplanner statistics file"),
        (lambda d: d["contexts"][0]["arms"][0]["durations_ms"].__setitem__(0, -1.0), ">= 0"),
        (
            lambda d: d["contexts"][0]["arms"][0]["durations_ms"].__setitem__(0, 1e999),
            "out of range",
        ),
        (lambda d: d["contexts"][0]["arms"][0]["censored"].pop(), "unequal length"),
        (lambda d: d["contexts"][0]["arms"][0]["clocks"].reverse(), "clocks not in"),
        (lambda d: d["contexts"][0].update(clock=1), "clocks not in"),
        (lambda d: d["contexts"][0]["arms"][0].update(arm=""), "length >= 1"),
    ],
)
def test_a_file_that_is_not_ours_is_refused_and_changes_nothing(tmp_path, edit, error):
    path = tmp_path / "stats.json"
    stats_file.save(path, "door", _learned().export())
    doc = _edited(json.loads(path.read_text()), edit)
    text = json.dumps(doc).replace("Infinity", "1e999")  # JSON has no inf: a huge number
    path.write_text(text)
    st = TimeToSolutionStats()
    st.record("RRT-cla", "door", 5.0, False)
    snap = st.snapshot()
    with pytest.raises(ValueError, match=error) as e:
        stats_file.load(path, "door", st)
    assert str(path) in str(e.value)
    assert st.snapshot() == snap


def test_a_file_that_is_not_json_is_refused(tmp_path):
    path = tmp_path / "stats.json"
    path.write_bytes(b"\x80\x04K\x01.")  # a pickle: never unpickled
    with pytest.raises(ValueError, match="not a metaplanner statistics file"):
        stats_file.load(path, "door", TimeToSolutionStats())
