"""bt_ros web's server side without a browser or ROS: what it refuses (methods, paths,
Host, too many streams), the event mailbox, and the replay endpoints' checks."""
from __future__ import annotations

import http.client
import json
import logging
import textwrap
import threading

import pytest

from bt_ros.web.hub import Hub
from bt_ros.web.replay import ReplayApi
from bt_ros.web.server import make_server

REPLAYED_TREE = """
root:
  sequence:
    name: mission
    children:
      - wait: {name: warmup, seconds: 0.3}
      - fallback:
          name: try
          children:
            - check: {name: door_open, expr: "1 > 2"}
            - wait: {name: knock, seconds: 0.2}
      - check: {name: final_check, expr: "2 > 3"}
"""


def record_run(path: str) -> None:
    """A run of REPLAYED_TREE recorded as the executor records it (Recorder + Store), on a manual clock from t=100."""
    from bt_ros.clock import ManualClock
    from bt_ros.loader import load_string
    from bt_ros.recording.recorder import Recorder
    from bt_ros.recording.store import Store

    clock = ManualClock(100.0)
    tree = load_string(textwrap.dedent(REPLAYED_TREE))
    tree.bind(clock=lambda: clock.now, logger=logging.getLogger("bt_ros.test_web"))
    recorder = Recorder(Store(path, meta={"node": "/replayed"}), lambda: clock.now)
    recorder.tree_installed(tree, "mission.yaml")
    while True:
        status = tree.tick()
        recorder.ticked(tree, status)
        if status.name != "RUNNING":
            break
        clock.advance(0.1)
    recorder.close()


@pytest.fixture
def server():
    hub = Hub(max_clients=2)
    srv = make_server("127.0.0.1", 0, hub, {}, {"mode": "live", "targets": []})
    thread = threading.Thread(target=srv.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
    thread.start()
    try:
        yield srv
    finally:
        srv.stopping.set()
        hub.close()
        srv.shutdown()
        srv.server_close()
        thread.join(timeout=2)


def request(srv, path: str, method: str = "GET", host: str | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", srv.server_address[1], timeout=5)
    headers = {"Host": host} if host else {}
    conn.request(method, path, headers=headers)
    r = conn.getresponse()
    return r.status, dict(r.getheaders()), r.read(), conn


def test_server_answers_get_of_its_own_files_only_with_a_strict_csp(server):
    status, headers, body, _ = request(server, "/")
    assert status == 200 and b'<script src="/app.js" defer></script>' in body
    csp = headers["Content-Security-Policy"]
    assert "script-src 'self'" in csp and "default-src 'none'" in csp and "unsafe" not in csp
    assert headers["X-Content-Type-Options"] == "nosniff" and headers["X-Frame-Options"] == "DENY"
    assert request(server, "/app.js")[1]["Content-Type"].startswith("text/javascript")
    for path in ("/../setup.py", "/static/../../setup.py", "/%2e%2e/setup.py", "/app.js/../../setup.py",
                 "/etc/passwd", "/static/app.js", "/app.js%00.py"):
        assert request(server, path)[0] == 404, path
    for method in ("POST", "PUT", "DELETE", "PATCH"):
        assert request(server, "/", method)[0] == 501, method
    assert request(server, "/", host="evil.example:8080")[0] == 421  # DNS rebinding
    assert request(server, "/", host="localhost:1")[0] == 200
    status, _, body, _ = request(server, "/api/config")
    assert status == 200 and json.loads(body) == {"mode": "live", "targets": []}
    assert request(server, "/api/nothing")[0] == 404


def test_event_streams_are_bounded_and_get_the_newest_state(server):
    hub = server.hub
    streams = []
    for _ in range(2):
        conn = http.client.HTTPConnection("127.0.0.1", server.server_address[1], timeout=5)
        conn.request("GET", "/events?executor=/a")
        r = conn.getresponse()
        assert r.status == 200 and r.getheader("Content-Type").startswith("text/event-stream")
        assert r.readline() == b"retry: 1000\n"
        streams.append((conn, r))
    assert request(server, "/events")[0] == 503  # the third page is refused, not queued
    for i in range(50):  # a slow page gets the latest snapshot, not a backlog
        hub.publish("tree", "/a", json.dumps({"n": i}))
    hub.publish("tree", "/b", json.dumps({"n": "other executor"}))
    conn, r = streams[0]
    r.readline()
    lines = [r.readline() for _ in range(3)]
    assert lines[0] == b"event: tree\n"
    assert json.loads(lines[1][len(b"data: "):]) in ({"n": 49}, {"n": 0})
    for conn, _ in streams:
        conn.close()


def test_mailbox_keeps_one_event_per_kind_and_executor():
    hub = Hub(max_clients=1)
    client = hub.join("/a")
    assert client is not None and hub.join("/b") is None
    hub.publish("tree", "/a", "1")
    hub.publish("diag", "/a", "x")
    hub.publish("tree", "/a", "2")
    hub.publish("tree", "/b", "ignored")
    hub.publish("fleet", "", "[]")
    assert client.take(0.1) == [("diag", "/a", "x"), ("tree", "/a", "2"), ("fleet", "", "[]")]
    assert client.take(0.01) == []
    hub.leave(client)
    assert hub.count == 0 and hub.join("/b") is not None


def test_replay_endpoints_answer_from_the_recording_and_refuse_bad_queries(tmp_path):
    path = str(tmp_path / "run.btrec")
    record_run(path)
    api = ReplayApi.open(path)
    try:
        calls = api.apis()
        info = calls["replay/info"]({})
        assert info["span"] == [100.0, 100.5] and info["node"] == "/replayed"
        assert info["strip"][0] == "RUNNING" and info["strip"][-1] == "FAILURE"
        failure = calls["replay/next"]({"t": "100", "status": "FAILURE"})
        assert failure["path"] == "mission/try/door_open" and failure["t"] == pytest.approx(100.3)
        assert failure["reason"] == "'1 > 2' is false"
        assert calls["replay/prev"]({"t": "100.3"})["t"] == pytest.approx(100.0)  # warmup kept RUNNING in between
        assert calls["replay/next"]({"t": "100.5"}) == {"t": None}
        doc = calls["replay/state"]({"t": "100.35"})
        assert doc["root"]["status"] == "RUNNING"
        for bad in ({}, {"t": "nan"}, {"t": "inf"}, {"t": "soon"}, {"t": "1" * 100}):
            with pytest.raises(ValueError):
                calls["replay/state"](bad)
        with pytest.raises(ValueError, match="status must be one of"):
            calls["replay/next"]({"t": "100", "status": "<b>"})
    finally:
        api.close()
    not_a_recording = tmp_path / "x.btrec"
    not_a_recording.write_text("hello")
    with pytest.raises(ValueError, match="not a bt_ros recording"):
        ReplayApi.open(str(not_a_recording))


def test_first_line_says_when_the_view_is_reachable_from_elsewhere():
    from bt_ros.web.server import first_line

    local = make_server("127.0.0.1", 0, Hub(), {}, {})
    other = make_server("127.0.0.2", 0, Hub(), {}, {})  # not "this machine only" as far as the view knows
    try:
        assert first_line(local, "127.0.0.1", "live view").startswith("bt_ros web: live view at http://127.0.0.1:")
        line = first_line(other, "127.0.0.2", "live view")
        assert line.startswith("bt_ros web: listening on 127.0.0.2:") and "reachable from other machines" in line
        assert other.open_host and not local.open_host
    finally:
        local.server_close()
        other.server_close()


def test_bt_ros_web_refuses_a_busy_port_and_a_file_that_is_not_a_recording(tmp_path, capsys):
    from bt_ros.cli import main

    busy = make_server("127.0.0.1", 0, Hub(), {}, {})
    try:
        port = str(busy.server_address[1])
        assert main(["web", "--port", port]) == 2
        assert f"cannot listen on 127.0.0.1:{port}" in capsys.readouterr().err
    finally:
        busy.server_close()
    junk = tmp_path / "notes.txt"
    junk.write_text("<script>alert(1)</script>\n")
    assert main(["web", "--replay", str(junk), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "not a bt_ros recording" in err and "alert" not in err, err  # a foreign file's content is never echoed
    assert main(["web", "--replay", str(tmp_path / "missing.btrec"), "--port", "0"]) == 2
    assert "no such file" in capsys.readouterr().err
