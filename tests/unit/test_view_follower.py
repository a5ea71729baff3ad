"""The log follower: tail -f over a real file, partial last lines, damaged lines, the reader's
verdict on the same file."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

from view_logs import estimate, measurement, write_log

from companion.fieldlog import read_field_log
from companion.view.follower import LogFollower


def test_a_log_written_by_the_writer_is_followed_line_by_line(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 3)
    follower = LogFollower(path)
    first = follower.read_new()
    assert [line.kind for line in first] == ["header", "event"] + ["measurement", "estimate",
                                                                   "estimate"] * 3
    assert [line.number for line in first] == list(range(1, 12))
    assert follower.read_new() == []  # nothing new, nothing repeated
    writer.write(measurement(3))
    (new,) = follower.read_new()
    assert (new.number, new.kind, new.data["waypoint_index"]) == (12, "measurement", 3)
    writer.close()


def test_a_line_is_taken_only_once_its_newline_is_written(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_log(path, 1).close()
    follower = LogFollower(path)
    before = len(follower.read_new())
    text = json.dumps({"kind": "estimate", **estimate(1).__dict__})
    with path.open("a", encoding="utf-8") as f:
        f.write(text[:40])
        f.flush()
        assert follower.read_new() == []
        assert follower.state.partial
        f.write(text[40:])
        f.flush()
        assert follower.read_new() == []
        f.write("\n")
        f.flush()
    (line,) = follower.read_new()
    assert (line.number, line.kind, line.data["radius95_m"]) == (before + 1, "estimate", 12.5)
    assert not follower.state.partial
    assert follower.state.damaged == []


def test_damaged_lines_are_skipped_and_counted_as_the_reader_counts_them(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    write_log(path, 2).close()
    with path.open("a", encoding="utf-8") as f:
        f.write("{not json\n")
        f.write('{"kind": "measurement", "waypoint_index": 1}\n')  # fields missing
        f.write('{"kind": "header", "schema_version": 1}\n')  # a second header
        f.write('["a", "list"]\n')
        f.write(json.dumps({"kind": "measurement", **measurement(2).__dict__}) + "\n")
    follower = LogFollower(path)
    lines = follower.read_new()
    reader = read_field_log(path)
    assert follower.state.damaged == list(reader.damaged_line_numbers) == [9, 10, 11, 12]
    assert sum(line.kind == "measurement" for line in lines) == len(reader.measurements) == 3
    assert sum(line.kind == "estimate" for line in lines) == len(reader.estimates)


def test_a_missing_log_is_waited_for_and_a_replaced_one_is_read_again(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    follower = LogFollower(path)
    assert follower.read_new() == []
    assert not follower.state.exists
    write_log(path, 2).close()
    assert len(follower.read_new()) == 8
    path.unlink()
    write_log(path, 1).close()  # shorter: another flight's log of the same name
    again = follower.read_new()
    assert [line.number for line in again] == [1, 2, 3, 4, 5]
    assert follower.state.lines == 5


async def test_follow_yields_appended_lines_within_a_poll(tmp_path: Path) -> None:
    path = tmp_path / "f.jsonl"
    writer = write_log(path, 1)
    stream = LogFollower(path, poll_s=0.02).follow()
    catch_up = await anext(stream)
    assert len(catch_up) == 5
    loop = asyncio.get_running_loop()
    writer.write(measurement(1))
    t0 = loop.time()
    (line,) = await asyncio.wait_for(anext(stream), 1.0)
    assert line.kind == "measurement"
    assert loop.time() - t0 < 0.25
    writer.close()
    await stream.aclose()


def test_an_estimate_logged_before_the_radius_fields_reads_them_as_none(tmp_path: Path) -> None:
    path = tmp_path / "old.jsonl"
    write_log(path, 0).close()
    old = {k: v for k, v in estimate(0).__dict__.items()
           if k not in ("radius95_m", "covariance_m2", "predicted_by", "crlb_m")}
    with path.open("a", encoding="utf-8") as f:
        f.write(json.dumps({"kind": "estimate", **old}) + "\n")
    (line,) = LogFollower(path).read_new()[-1:]
    assert line.kind == "estimate"
    (est,) = read_field_log(path).estimates
    assert (est.radius95_m, est.covariance_m2, est.predicted_by, est.crlb_m) == (None,) * 4
