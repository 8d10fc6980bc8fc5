"""The search's journal: JSON lines that survive a crash, a cut line or garbage appended."""

import json
import logging
import os

from salas_ray.reporting import read_json_lines
from salas_ray.search.journal import append_line, rewrite_lines


def test_lines_append_and_read_back(tmp_path):
    path = str(tmp_path / "sub" / "search_log.jsonl")
    append_line(path, {"event": "suggested", "dim": 2})
    append_line(path, {"event": "done", "result": 2})
    assert read_json_lines(path) == [{"event": "suggested", "dim": 2}, {"event": "done", "result": 2}]


def test_garbage_appended_is_skipped_with_one_warning_and_never_swallows_the_next_record(tmp_path, caplog):
    path = str(tmp_path / "search_log.jsonl")
    append_line(path, {"event": "step", "dim": 2})
    with open(path, "a") as f:
        f.write('{"event": "st')  # a line cut short (or garbage), with no newline after it
    append_line(path, {"event": "done", "result": 1})
    with caplog.at_level(logging.WARNING):
        rows = read_json_lines(path, warn=True)
    assert rows == [{"event": "step", "dim": 2}, {"event": "done", "result": 1}]  # the done line is whole
    assert [r.getMessage() for r in caplog.records] == [f"skipping a corrupt line in {path}"]


def test_rewrite_replaces_the_file_whole_and_leaves_no_temp_file(tmp_path):
    path = tmp_path / "search_log.jsonl"
    path.write_text("garbage\n")
    rewrite_lines(str(path), [{"event": "restored"}])
    assert [json.loads(line) for line in path.read_text().splitlines()] == [{"event": "restored"}]
    assert os.listdir(tmp_path) == ["search_log.jsonl"]
