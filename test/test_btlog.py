""".btlog (BehaviorTree.CPP's FileLogger2): one written by behaviortreepy and one written
by bt_ros from a recording of the same tree are read by the same reader and agree."""
from __future__ import annotations

import os
import struct
import time
import xml.etree.ElementTree as ET

import pytest

from bt_ros import ManualClock, load_file
from bt_ros.btcpp.btlog import MAGIC, BtlogError, from_recording, read
from bt_ros.cli import main as bt_ros_main
from bt_ros.recording.recorder import Recorder
from bt_ros.recording.store import Store

bt = pytest.importorskip("behaviortreepy")

TREE = """<root BTCPP_format="4" main_tree_to_execute="MainTree">
  <BehaviorTree ID="MainTree">
    <Sequence name="seq">
      <Script code="x:=3"/>
      <Fallback><AlwaysFailure/><AlwaysSuccess/></Fallback>
    </Sequence>
  </BehaviorTree>
</root>
"""


def shape(xml: str) -> tuple:
    """(ID or '*' for bt_ros's own IDs, uid, children) of the main tree."""
    main = ET.fromstring(xml).find("BehaviorTree")
    assert main is not None

    def walk(el: ET.Element) -> tuple:
        return ("*" if el.tag.startswith("BtRos") else el.tag, int(el.attrib["_uid"]), tuple(walk(c) for c in el))

    (top,) = list(main)
    return walk(top)


def same(a: tuple, b: tuple) -> bool:
    return (b[0] in ("*", a[0]) and a[1] == b[1] and len(a[2]) == len(b[2])
            and all(same(x, y) for x, y in zip(a[2], b[2])))


def btcpp_log(path: str, ticks: int) -> None:
    tree = bt.BehaviorTreeFactory().create_tree_from_text(TREE)
    logger = bt.FileLogger(tree, path)
    size = os.path.getsize(path)
    for _ in range(ticks):
        tree.tick_once()
    # FileLogger2's writer thread writes every 10 ms, and its destructor may drop what is
    # still queued: wait until the transitions are in the file.
    deadline, last, still = time.monotonic() + 5, size, 0
    while still < 10 and time.monotonic() < deadline:  # 100 ms without growth, after some
        time.sleep(0.01)
        now = os.path.getsize(path)
        still = still + 1 if now == last and now > size else 0
        last = now
    logger.flush()
    del logger


def bt_ros_recording(tmp_path, ticks: int) -> str:
    tree_path = tmp_path / "tree.xml"
    tree_path.write_text(TREE)
    tree = load_file(str(tree_path))
    clock = ManualClock(100.0)
    tree.bind(clock=clock)
    rec = str(tmp_path / "rec.sqlite")
    recorder = Recorder(Store(rec, meta={"node": "/test"}), clock)
    recorder.tree_installed(tree, str(tree_path))
    for _ in range(ticks):
        clock.advance(0.1)
        recorder.ticked(tree, tree.tick())
    recorder.close()
    return rec


def test_both_logs_read_the_same(tmp_path):
    theirs = str(tmp_path / "btcpp.btlog")
    btcpp_log(theirs, 2)
    rec = bt_ros_recording(tmp_path, 2)
    ours = str(tmp_path / "bt_ros.btlog")
    count, loads = from_recording(rec, ours)
    assert loads == 1 and count > 0

    a, b = read(theirs), read(ours)
    assert a.trailing == b.trailing == 0
    assert same(shape(a.xml), shape(b.xml)), (shape(a.xml), shape(b.xml))
    assert len(b.transitions) == count
    for log in (a, b):
        assert {uid for _t, uid, _s in log.transitions} <= set(range(1, 6))
        assert all(0 <= s <= 4 for _t, _u, s in log.transitions)
        times = [t for t, _u, _s in log.transitions]
        assert times == sorted(times) and times[-1] < 10_000_000
    # the same results for the same nodes, twice (two runs)
    def results(log) -> list[tuple[int, int]]:
        return sorted((uid, s) for _t, uid, s in log.transitions if s in (2, 3))
    assert results(b) == results(a) == sorted([(1, 2), (2, 2), (3, 2), (4, 3), (5, 2)] * 2)
    assert b.first_us == 100_000_000  # the recording's ROS time of the load, in microseconds
    assert [t for t, uid, s in b.transitions if (uid, s) == (1, 2)] == [100_000, 200_000]


def test_reader_refuses_what_is_not_a_btlog(tmp_path):
    bad = tmp_path / "bad.btlog"
    bad.write_bytes(b"not a btlog at all")
    with pytest.raises(BtlogError, match="not a BehaviorTree.CPP"):
        read(str(bad))
    bad.write_bytes(MAGIC + b"\x01" + struct.pack("<i", 1 << 30) + b"<root/>")
    with pytest.raises(BtlogError, match="length"):
        read(str(bad))
    bad.write_bytes(MAGIC + b"\x01" + struct.pack("<i", 7) + b"<root/>")
    with pytest.raises(BtlogError, match="truncated"):
        read(str(bad))
    # a file still being written: the partial last record is counted, not read
    good = MAGIC + b"\x01" + struct.pack("<i", 7) + b"<root/>" + struct.pack("<q", 5)
    bad.write_bytes(good + bytes(9) + b"\x01\x02")
    log = read(str(bad))
    assert (log.first_us, log.transitions, log.trailing) == (5, [(0, 0, 0)], 2)
    with pytest.raises(BtlogError, match="(?i)no such file"):
        read(str(tmp_path / "missing.btlog"))


def test_cli_writes_a_btlog(tmp_path, capsys):
    rec = bt_ros_recording(tmp_path, 1)
    out = str(tmp_path / "run.btlog")
    assert bt_ros_main(["log", rec, "--btlog", out]) == 0
    assert "wrote" in capsys.readouterr().out
    assert len(read(out).transitions) == 5
    assert bt_ros_main(["log", rec, "--btlog", str(tmp_path / "run.txt")]) == 2
    assert bt_ros_main(["log", rec, "--btlog", out, "--load", "3"]) == 1
    assert "no load 3" in capsys.readouterr().err
    assert bt_ros_main(["log", str(tmp_path / "tree.xml"), "--btlog", out]) == 1
    same_file = tmp_path / "rec.btlog"
    os.link(rec, same_file)
    assert bt_ros_main(["log", str(same_file), "--btlog", str(same_file)]) == 2
    assert "not overwritten" in capsys.readouterr().err
