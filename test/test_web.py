"""``bt_ros web`` in a real headless Chromium, against real executors (subprocesses) and
the simulated robot: what a person sees on the page, as the trees run.

Needs Debian's Chromium (``apt-get install chromium``) and Playwright for Python (the
``test`` extra); Playwright drives the system's /usr/bin/chromium, it downloads no browser.
Without them the tests skip, saying how to install them. One browser and one
``bt_ros web`` for the whole module. ``BT_ROS_SAVE_SCREENSHOTS=1`` also saves the
README's screenshot as docs/img/web_view.png.
"""
from __future__ import annotations

import base64
import os
import re
import select
import shutil
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from conftest import REPO, TREES

CHROMIUM = os.environ.get("BT_ROS_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
if not os.path.exists(CHROMIUM) and os.environ.get("BT_ROS_REQUIRE_BROWSER") == "1":  # set by .ci/run
    pytest.fail(f"BT_ROS_REQUIRE_BROWSER=1 and no Chromium at {CHROMIUM}: the web view must be tested", pytrace=False)
if not os.path.exists(CHROMIUM):
    pytest.skip("no Chromium for the web view tests: install it with 'apt-get install -y chromium' "
                "(Debian) and set BT_ROS_CHROMIUM if it is elsewhere", allow_module_level=True)
sync_api = pytest.importorskip("playwright.sync_api", reason="no Playwright for the web view tests: "
                               "pip install -e '.[test]' (or pip install playwright; no 'playwright install' needed)")
pytest.importorskip("rclpy")

from std_msgs.msg import Int32  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from ros_helpers import ExecutorProcess, Peer, SimInThread  # noqa: E402

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage"]
#: Status colours of the page (style.css): RUNNING, SUCCESS, FAILURE.
COLOURS = {"RUNNING": (0xF0, 0xC0, 0x40), "SUCCESS": (0x60, 0xC0, 0x60), "FAILURE": (0xE0, 0x60, 0x60)}
GATE_TREE = """
root:
  reactive_fallback:
    name: gatekeeper
    children:
      - condition: {name: gate, topic: gate, type: std_msgs/msg/Int32, expr: "msg.data % 2 == 1"}
      - check: {name: never, expr: "1 > 2"}
      - wait: {name: hold, seconds: 1000}
"""
HOSTILE_TREE = """
blackboard: {note: "<script>alert(1)</script>"}
root:
  sequence:
    name: "<img src=x onerror=alert(1)>"
    children:
      - log: "<script>alert(2)</script>"
      - wait: {name: "<script>alert(3)<script>", seconds: 1000}
"""


def big_tree(groups: int = 30, fallbacks: int = 8) -> str:
    """A reactive tree of 1 + groups * (1 + fallbacks * 5) + 1 nodes (1232 by default), all ticked every tick."""
    lines = ["root:", "  reactive_sequence:", "    name: big", "    children:"]
    for g in range(groups):
        lines += ["      - sequence:", f"          name: group_{g}", "          children:"]
        for f in range(fallbacks):
            lines += ["            - fallback:", f"                name: try_{g}_{f}", "                children:"]
            lines += [f"                  - check: {{name: leaf_{g}_{f}_{i}, expr: '1 > 2'}}" for i in range(3)]
            lines += [f"                  - check: {{name: leaf_{g}_{f}_3, expr: '1 < 2'}}"]
    lines += ["      - wait: {name: forever, seconds: 1000000}"]
    return "\n".join(lines) + "\n"


SMALL_TREE = """
root:
  sequence:
    name: patrol
    children:
      - wait: {name: pause, seconds: 1000}
"""


@pytest.fixture(scope="module")
def browser():
    # launch() gives the browser a fresh temporary profile of its own (--user-data-dir), removed at close.
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        try:
            yield b
        finally:
            b.close()


class WebProcess:
    """``bt_ros web ... --port 0`` as users start it; ``url`` comes from its first line."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([BT_ROS, "web", "--port", "0", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, text=True, env=os.environ.copy())
        ready, _, _ = select.select([self.proc.stdout], [], [], 20.0)
        self.first_line = self.proc.stdout.readline() if ready else ""
        match = re.search(r"http://127\.0\.0\.1:(\d+)/", self.first_line)
        if not (match and "this machine only" in self.first_line):
            self.stop()
            raise AssertionError(f"bt_ros web did not say where it serves: {self.first_line!r}")
        self.url = match.group(0)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=10)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()


@pytest.fixture(scope="module")
def web():
    server = WebProcess()
    try:
        yield server.url
    finally:
        assert server.stop() == 0


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1600, "height": 900})
    pg = context.new_page()
    pg.dialogs = []  # alert() from injected text would land here
    pg.errors = []

    def on_dialog(dialog):
        pg.dialogs.append(dialog.message)
        dialog.dismiss()

    pg.on("dialog", on_dialog)
    pg.on("pageerror", lambda exc: pg.errors.append(str(exc)))
    yield pg
    context.close()
    assert not pg.errors, pg.errors


def write_tree(folder, name: str, text: str) -> str:
    path = os.path.join(str(folder), name)
    with open(path, "w") as f:
        f.write(textwrap.dedent(text))
    return path


def statuses(pg) -> dict[str, str]:
    return pg.evaluate("Object.fromEntries([...document.querySelectorAll('#nodes g.node')]"
                       ".map(g => [g.dataset.path, g.dataset.status || '']))")


def listed(pg) -> dict[str, str]:
    """The side list: executor -> 'yes' (present) or 'no' (marked gone)."""
    return pg.evaluate("Object.fromEntries([...document.querySelectorAll('#executors li')]"
                       ".map(li => [li.dataset.name, li.dataset.present]))")


def wait_until(pg, predicate, timeout: float = 15.0, what: str = "condition"):
    end = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what} not seen within {timeout} s")
        pg.wait_for_timeout(50)


COUNT_COLOURS = """async ([data, colours]) => {
    const img = new Image();
    img.src = "data:image/png;base64," + data;
    await img.decode();
    const canvas = document.createElement("canvas");
    canvas.width = img.width; canvas.height = img.height;
    const ctx = canvas.getContext("2d");
    ctx.drawImage(img, 0, 0);
    const px = ctx.getImageData(0, 0, img.width, img.height).data;
    const counts = {distinct: 0, width: img.width, height: img.height};
    const seen = new Set();
    for (const name of Object.keys(colours)) counts[name] = 0;
    for (let i = 0; i < px.length; i += 4) {
        seen.add((px[i] << 16) | (px[i + 1] << 8) | px[i + 2]);
        for (const [name, rgb] of Object.entries(colours))
            if (Math.abs(px[i] - rgb[0]) <= 6 && Math.abs(px[i + 1] - rgb[1]) <= 6 && Math.abs(px[i + 2] - rgb[2]) <= 6) counts[name]++;
    }
    counts.distinct = seen.size;
    return counts;
}"""


def colour_counts(pg, path: str) -> dict[str, int]:
    """Pixels of each status colour in the PNG at ``path``, decoded by the browser in a blank page of its own."""
    with open(path, "rb") as f:
        data = base64.b64encode(f.read()).decode("ascii")
    blank = pg.context.new_page()
    try:
        return blank.evaluate(COUNT_COLOURS, [data, COLOURS])
    finally:
        blank.close()


def test_live_view_follows_the_demo_tree_on_the_simulated_robot(web, page, tmp_path):
    """Statuses change in the DOM as the tree runs, the running path is highlighted, a
    failure reason appears, the state machine, blackboard and tick statistics are shown."""
    # motions of 0.8 s: the three picks take ~8 s, so a browser that is slow to start (a loaded CI
    # machine) still sees them; with 0.25 s the mission could be over before the page was ready
    with SimInThread(motion_time=0.8, gripper_time=0.1, battery_initial=0.9, battery_idle_drain=0.0,
                     pregrasp_miss_every=2, fail_grasp_every=3) as _sim:
        ex = ExecutorProcess(str(tmp_path), os.path.join(TREES, "demo.yaml"), "-r", "__node:=web_demo",
                             "-p", "on_finish:=restart", "-p", "tick_rate_hz:=20.0")
        try:
            page.goto(web + "?executor=/web_demo")
            wait_until(page, lambda: listed(page).get("/web_demo") == "yes", 20, "/web_demo in the side list")
            seen: dict[str, set[str]] = {}
            reason = ""
            highlighted_ok = False
            end = time.monotonic() + 25
            while time.monotonic() < end:
                for path, status in statuses(page).items():
                    seen.setdefault(path, set()).add(status)
                if not reason:
                    reason = page.evaluate("[...document.querySelectorAll('#nodes text.reason')]"
                                           ".map(t => t.textContent).find(t => t) || ''")
                if not highlighted_ok:
                    highlighted_ok = page.evaluate("""() => {
                        const on = [...document.querySelectorAll('#nodes g.node.onpath')].map(g => g.dataset.path);
                        const running = (window.btView && document.querySelectorAll('#nodes g.node.onpath.st-RUNNING').length);
                        if (!on.length || !running) return false;
                        // every highlighted node's parent is highlighted too, up to the root
                        const root = document.querySelector('#nodes g.node').dataset.path;
                        return on.includes(root) && on.every(p => p === root || on.some(q => p.startsWith(q + '/') || p.startsWith(q + '[')));
                    }""")
                changed = [p for p, s in seen.items() if {"RUNNING", "SUCCESS"} <= s]
                if (reason and highlighted_ok and len(changed) >= 3 and any(p.endswith("move_to_object") for p in changed)
                        and any("FAILURE" in s for s in seen.values())):
                    break
                page.wait_for_timeout(40)
            changed = sorted(p for p, s in seen.items() if {"RUNNING", "SUCCESS"} <= s)
            assert len(changed) >= 3, seen
            assert any(p.endswith("move_to_object") for p in changed), changed
            assert highlighted_ok, "no highlighted path from the root to a RUNNING leaf"
            assert reason.startswith("✗ "), reason
            # The state machine's states, the current one marked; the blackboard; tick statistics.
            states = page.evaluate("[...document.querySelectorAll('#machines li.state')].map(li => li.dataset.state)")
            assert {"starting", "nominal", "charging"} <= set(states), states
            assert page.locator("#machines li.state.current").count() == 1
            board = page.locator("#blackboard").inner_text()
            assert "picked" in board and "goal" in board, board
            stats = page.locator("#stats").inner_text()
            assert "rate (Hz)" in stats and "worst tick (ms)" in stats and "overruns" in stats, stats
            # A screenshot with the status colours, not a blank page.
            wait_until(page, lambda: page.locator("#nodes g.node.st-RUNNING").count() > 0
                       and page.locator("#nodes g.node.st-SUCCESS").count() > 0, 10, "RUNNING and SUCCESS nodes")
            shot = str(tmp_path / "live.png")
            page.screenshot(path=shot)
            counts = colour_counts(page, shot)
            assert counts["distinct"] > 20 and counts["RUNNING"] > 50 and counts["SUCCESS"] > 50, counts
            if os.environ.get("BT_ROS_SAVE_SCREENSHOTS") == "1":
                os.makedirs(os.path.join(REPO, "docs", "img"), exist_ok=True)
                shutil.copy(shot, os.path.join(REPO, "docs", "img", "web_view.png"))
        finally:
            assert ex.stop() == 0, ex.output()


def test_update_latency_hot_reload_and_hostile_names(web, page, tmp_path):
    """A state change reaches the DOM fast (measured: message to the executor -> DOM
    change); a reloaded tree replaces the drawing without a page reload; names, log text
    and blackboard values that look like HTML show as text and run nothing."""
    tree = write_tree(tmp_path, "gate.yaml", GATE_TREE)
    ex = ExecutorProcess(str(tmp_path), tree, "-r", "__ns:=/web_r1", "-r", "__node:=gate_exec",
                         "-p", "on_finish:=restart")
    name = "/web_r1/gate_exec"
    try:
        with Peer("web_probe") as peer:
            pub = peer.node.create_publisher(Int32, "/web_r1/gate", 10)
            page.goto(web + "?executor=" + name)
            wait_until(page, lambda: statuses(page).get("gatekeeper/hold") == "RUNNING", 20, "hold RUNNING")
            reasons = [t for t in page.locator("#nodes text.reason").all_text_contents() if t]
            assert len(reasons) == 2 and any("1 > 2" in t for t in reasons), reasons  # gate and never failed
            page.evaluate("""() => { window.gateFlips = [];
                new MutationObserver(records => { for (const r of records) {
                    const g = r.target; if (g.dataset.path === 'gatekeeper/gate' && r.oldValue !== g.dataset.status)
                        window.gateFlips.push({at: Date.now(), status: g.dataset.status}); } })
                .observe(document.getElementById('nodes'), {subtree: true, attributes: true,
                         attributeFilter: ['data-status'], attributeOldValue: true}); window.marker = 'same page'; }""")
            latencies = []
            for i in range(1, 17):
                expected = "SUCCESS" if i % 2 == 1 else "FAILURE"
                peer.spin(0.12 + 0.037 * (i % 5))  # not in step with the executor's 10 Hz ticks
                before = page.evaluate("window.gateFlips.length")
                sent = time.time() * 1000.0
                pub.publish(Int32(data=i))
                peer.spin(0.0)
                script = f"window.gateFlips.slice({before}).find(f => f.status === '{expected}')"
                flip = wait_until(page, lambda script=script: page.evaluate(script), 5, f"gate {expected} in the DOM")
                latencies.append(flip["at"] - sent)
            latencies.sort()
            median, worst = latencies[len(latencies) // 2], latencies[-1]
            print(f"\nweb view latency, message to the executor -> DOM change: median {median:.0f} ms, "
                  f"worst {worst:.0f} ms over {len(latencies)} changes (tree_topic_period 0.05 s, the default)")
            assert median < 100, latencies
            assert worst < 400, latencies

            # Hot reload: the new tree replaces the old drawing, on the same page.
            draws = page.evaluate("window.btView.draws")
            write_tree(tmp_path, "gate.yaml", HOSTILE_TREE)
            assert peer.call(Trigger, name + "/reload").success
            hostile = "<img src=x onerror=alert(1)>"
            wait_until(page, lambda: hostile in statuses(page), 15, "the reloaded tree")
            paths = statuses(page)
            assert not any(p.startswith("gatekeeper") for p in paths), paths
            assert page.evaluate("window.marker") == "same page"
            assert page.evaluate("window.btView.draws") > draws
            # Shown as text, character for character...
            labels = page.locator("#nodes text.label").all_text_contents()
            assert "→ " + hostile in labels and "<script>alert(3)<script>" in labels, labels
            assert "<script>alert(2)</script>" in " ".join(page.locator("#nodes text.sub").all_text_contents())
            assert '"<script>alert(1)</script>"' in page.locator("#blackboard").inner_text()
            page.locator("#nodes g.node[data-path='<img src=x onerror=alert(1)>']").click()
            selected = page.locator("#selected").inner_text()
            assert "<img src=x onerror=alert(1)>" in selected and "sequence" in selected, selected
            # ...and nothing ran: no dialog, no element made of the text.
            page.wait_for_timeout(300)
            assert page.dialogs == []
            assert page.evaluate("document.querySelectorAll('img').length") == 0
            assert page.evaluate("document.scripts.length") == 1
    finally:
        assert ex.stop() == 0, ex.output()


def test_fleet_lists_executors_of_two_namespaces_and_marks_a_stopped_one_gone(web, page, tmp_path):
    """...and the second one runs a tree of 1232 nodes: it opens collapsed, search finds and
    opens a deep node, expand all draws every node."""
    a = ExecutorProcess(str(tmp_path), write_tree(tmp_path, "small.yaml", SMALL_TREE), "-r", "__ns:=/web_fleet_a")
    b = ExecutorProcess(str(tmp_path), write_tree(tmp_path, "big.yaml", big_tree()), "-r", "__ns:=/web_fleet_b")
    try:
        page.goto(web)
        names = ("/web_fleet_a/bt_executor", "/web_fleet_b/bt_executor")
        wait_until(page, lambda: all(listed(page).get(n) == "yes" for n in names), 20, "both executors listed")

        def badges():
            return page.evaluate("Object.fromEntries([...document.querySelectorAll('#executors li')]"
                                 ".map(li => [li.dataset.name, li.querySelector('.badge').textContent]))")

        wait_until(page, lambda: badges()[names[0]] == badges()[names[1]] == "RUNNING", 10, "both roots RUNNING")
        page.locator(f"#executors li[data-name='{names[1]}']").click()
        wait_until(page, lambda: page.locator("#executor-title").inner_text() == names[1], 10, "the chosen executor")
        wait_until(page, lambda: statuses(page).get("big/forever") == "RUNNING", 10, "its tree")
        total = 1232
        drawn = page.locator("#nodes g.node").count()
        assert drawn <= 300 and f"{total} nodes ({total - drawn} collapsed)" == page.locator("#node-count").inner_text()
        assert statuses(page)["big"] == "RUNNING" and "big/forever" in statuses(page)  # the running path stays open
        page.fill("#search", "leaf_29_7_2")
        page.press("#search", "Enter")
        wait_until(page, lambda: statuses(page).get("big/group_29/try_29_7/leaf_29_7_2") == "FAILURE", 5, "the match")
        assert page.locator("#nodes g.node.match").count() == 1
        started = time.monotonic()
        page.click("#expand")
        assert page.locator("#nodes g.node").count() == total
        drew_ms = (time.monotonic() - started) * 1000
        print(f"\nweb view: expand all on {total} nodes: {drew_ms:.0f} ms from the click to the count "
              f"(building the drawing: {page.evaluate('window.btView.drawMs'):.0f} ms)")
        assert statuses(page)["big/group_3/try_3_3/leaf_3_3_3"] == "SUCCESS"
        assert b.stop() == 0
        wait_until(page, lambda: listed(page).get(names[1]) == "no", 15, "the stopped executor marked gone")
        assert listed(page).get(names[0]) == "yes"
        assert page.locator(f"#executors li[data-name='{names[1]}'] .badge").inner_text() == "gone"
        # Killed, it cannot say goodbye: DDS keeps its topic until the lease runs out, but its
        # /diagnostics stop, and the list says so within SILENT_AFTER (3.5 s).
        a.stop(signal.SIGKILL)
        wait_until(page, lambda: badges()[names[0]] == "silent", 10, "the killed executor marked silent")
    finally:
        for ex in (a, b):
            if ex.proc.poll() is None:
                ex.stop()


def test_replay_timeline_steps_jumps_to_failures_and_plays(page, tmp_path):
    """``bt_ros web --replay``: the page's timeline lands on the states the recording holds."""
    from test_web_server import record_run

    from bt_ros.recording.reader import Recording

    path = str(tmp_path / "run.btrec")
    record_run(path)
    rec = Recording.open(path)
    server = WebProcess("--replay", path)
    try:
        assert "replay of" in server.first_line
        page.goto(server.url)
        page.wait_for_selector("#timeline:not([hidden])")
        wait_until(page, lambda: statuses(page).get("mission/warmup") == "RUNNING", 10, "the first moment")
        strip = page.evaluate("[...document.querySelectorAll('#strip rect')].map(r => r.getAttribute('class'))")
        assert strip[0] == "RUNNING" and strip[-1] == "FAILURE", strip

        def expected(t):
            out = {}

            def walk(item):
                out[item["path"]] = item["status"]
                for child in item.get("children") or []:
                    walk(child)
            walk(rec.state_at(t)["root"])
            return out

        failure = rec.next_transition(rec.span()[0], "FAILURE")
        assert failure.path == "mission/try/door_open"
        page.click("#next-failure")
        wait_until(page, lambda: statuses(page).get("mission/try/door_open") == "FAILURE", 5, "the first FAILURE")
        assert statuses(page) == expected(failure.t)
        assert "0.300 s" in page.locator("#time-label").inner_text()
        assert any("'1 > 2' is false" in t for t in page.locator("#nodes text.reason").all_text_contents())
        page.click("#next")  # the next transition: the run's end
        wait_until(page, lambda: statuses(page).get("mission") == "FAILURE", 5, "the run's end")
        assert statuses(page) == expected(rec.span()[1])
        page.click("#prev")
        wait_until(page, lambda: statuses(page).get("mission") == "RUNNING", 5, "back one transition")
        assert statuses(page) == expected(failure.t)
        # Play from the start at 10x: the run ends (0.5 s of ROS time) within a second or so.
        page.evaluate("window.btReplay.seek(window.btReplay.state.span[0])")
        page.select_option("#speed", "10")
        page.click("#play")
        wait_until(page, lambda: page.locator("#root-badge").inner_text() == "FAILURE", 10, "the end, played")
        wait_until(page, lambda: page.locator("#play").inner_text() == "play", 5, "playing stopped at the end")
    finally:
        rec.close()
        assert server.stop() == 0


def test_demo_web_prints_the_address_of_a_page_that_shows_the_mission(page, tmp_path):
    env = os.environ.copy()
    env["TMPDIR"] = str(tmp_path)
    proc = subprocess.Popen([BT_ROS, "demo", "--headless", "--web", "--speed", "2", "--timeout", "60"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    try:
        url, lines = None, []
        end = time.monotonic() + 20
        while url is None and time.monotonic() < end:
            ready, _, _ = select.select([proc.stdout], [], [], 1.0)
            if ready:
                line = proc.stdout.readline()
                lines.append(line)
                match = re.search(r"in the browser: (http://127\.0\.0\.1:\d+/\?executor=(\S+))", line)
                url = match.group(1) if match else None
        assert url, lines
        page.goto(url)
        wait_until(page, lambda: statuses(page).get("robot") == "RUNNING", 15, "the demo's tree, running")
        assert listed(page) == {url.rsplit("=", 1)[1]: "yes"}  # its own executor only
        proc.send_signal(signal.SIGINT)  # Ctrl-C: the demo stops its children and its web view
        out, _ = proc.communicate(timeout=30)
        assert proc.returncode == 128 + signal.SIGINT and "demo interrupted" in out, "".join(lines) + out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
