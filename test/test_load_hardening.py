"""Tree files are untrusted input (anyone on the DDS domain can set ``tree_file``):
every hostile file here must be refused with one positioned error, quickly and
without quoting files that are not tree files (bt_ros issue 8, items 1, 6 and 8).
"""
from __future__ import annotations

import os
import resource
import shutil
import subprocess
import sys
import threading
import time

import pytest

from bt_ros import SUCCESS, TreeLoadError, load_file, load_string
from bt_ros.loader import MAX_FILES, LoadLimits
from bt_ros.paths import PackagePathError, package_share_dirs, resolve_package_url
from bt_ros.registry import default_registry
from bt_ros.yaml_source import MAX_BYTES

from conftest import TREES

BT_ROS = shutil.which("bt_ros") or os.path.join(os.path.dirname(sys.executable), "bt_ros")
ROOT = "root: {always_success: {}}\n"
#: The issue's bound for any load, whatever the file.
BOUND_S = 5.0


def load_errors(path: str, **kw) -> list:
    with pytest.raises(TreeLoadError) as info:
        load_file(str(path), **kw)
    for d in info.value.errors:
        assert d.file and d.line >= 1, f"unpositioned diagnostic: {d}"
    return info.value.errors


def one_error(path, **kw):
    errors = load_errors(path, **kw)
    assert len(errors) == 1, [str(e) for e in errors]
    return errors[0]


def timed(fn, *args, **kw):
    start = time.monotonic()
    try:
        result = fn(*args, **kw)
    finally:
        elapsed = time.monotonic() - start
    return result, elapsed


def run_with_timeout(fn, timeout: float = 10.0):
    """Run ``fn`` in a thread so that a regression (a blocking open) fails instead of hanging."""
    outcome: dict = {}

    def target():
        try:
            outcome["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the test thread
            outcome["error"] = exc

    worker = threading.Thread(target=target, daemon=True)
    worker.start()
    worker.join(timeout)
    assert not worker.is_alive(), f"loading did not finish within {timeout} s (blocked?)"
    if "error" in outcome:
        raise outcome["error"]
    return outcome.get("value")


# -- item 1: FIFOs, devices, /proc, directories ------------------------------------
def test_hardening_fifo_include_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe.yaml")
    (tmp_path / "t.yaml").write_text("include: [pipe.yaml]\n" + ROOT)
    err = run_with_timeout(lambda: one_error(tmp_path / "t.yaml"))
    assert (err.file, err.line, err.column) == (str(tmp_path / "t.yaml"), 1, 11)
    assert "FIFO" in err.message and "not a regular file" in err.message


def test_hardening_fifo_as_the_tree_file_refused(tmp_path):
    os.mkfifo(tmp_path / "pipe.yaml")
    err = run_with_timeout(lambda: one_error(tmp_path / "pipe.yaml"))
    assert err.line == 1 and "not a regular file" in err.message


@pytest.mark.parametrize("target, what", [("/dev/zero", "a device"), ("/proc/self/status", "system file"),
                                          ("/sys/kernel/mm", "system file"), (".", "a directory")])
def test_hardening_special_files_refused_before_reading(tmp_path, target, what):
    (tmp_path / "t.yaml").write_text(f"include: ['{target}']\n" + ROOT)
    err = run_with_timeout(lambda: one_error(tmp_path / "t.yaml"))
    assert err.line == 1 and what in err.message


# -- item 2: size before reading, UTF-8 ------------------------------------------------
def test_hardening_huge_file_refused_by_its_size_without_reading_it(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:
        f.truncate(64 * MAX_BYTES)  # sparse: 512 MiB that reading would have to allocate
    (tmp_path / "t.yaml").write_text("include: [big.yaml]\n" + ROOT)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    err, elapsed = timed(one_error, tmp_path / "t.yaml")
    assert "larger than 8 MiB" in err.message and err.line == 1
    assert elapsed < 1.0
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 50 * 1024  # KiB


def test_hardening_invalid_utf8_is_positioned(tmp_path):
    (tmp_path / "t.yaml").write_bytes(b"root:\n  wait: 1 # caf\xe9\n")
    err = one_error(tmp_path / "t.yaml")
    assert (err.line, err.column) == (2, 16) and "not UTF-8" in err.message


# -- item 3: alias bombs -----------------------------------------------------------------
def _alias_bomb(depth: int = 8, width: int = 9) -> str:
    lines = ["blackboard:", "  a0: &a0 [" + ", ".join(["x"] * width) + "]"]
    for i in range(1, depth + 1):
        lines.append(f"  a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * width) + "]")
    return "\n".join(lines) + "\n" + ROOT


def test_hardening_alias_bomb_refused_at_the_alias(tmp_path):
    (tmp_path / "t.yaml").write_text(_alias_bomb())
    err, elapsed = timed(one_error, tmp_path / "t.yaml")
    assert "expand the file to more than" in err.message
    assert err.line >= 3 and err.column > 1  # at an alias, not at the file
    assert elapsed < BOUND_S


def test_hardening_anchors_aliases_and_merge_keys_still_work():
    tree = load_string("""
blackboard:
  base: &base {speed: 1.5, mode: auto}
  copy: *base
  merged: {<<: *base, mode: manual}
root: {always_success: {}}
""")
    assert tree.blackboard["copy"] == {"speed": 1.5, "mode": "auto"}
    assert tree.blackboard["merged"] == {"speed": 1.5, "mode": "manual"}


# -- item 4: include diamonds, file count --------------------------------------------------
def test_hardening_include_diamond_reads_each_file_once(tmp_path):
    levels = 20  # 2^20 include paths
    for level in range(1, levels + 1):
        for side in "ab":
            if level < levels:
                text = f"include: [d{level + 1}a.yaml, d{level + 1}b.yaml]\n"
            else:
                text = f"subtrees:\n  leaf_{side}: {{always_success: {{}}}}\n"
            (tmp_path / f"d{level}{side}.yaml").write_text(text)
    (tmp_path / "t.yaml").write_text("include: [d1a.yaml, d1b.yaml]\nroot: {sequence: [{subtree: leaf_a}, {subtree: leaf_b}]}\n")
    tree, elapsed = timed(load_file, str(tmp_path / "t.yaml"))
    assert tree.tick() is SUCCESS
    assert elapsed < 2.0


def test_hardening_too_many_included_files_refused(tmp_path):
    names = [f"f{i}.yaml" for i in range(MAX_FILES + 5)]
    for i, name in enumerate(names):
        (tmp_path / name).write_text(f"blackboard: {{k{i}: {i}}}\n")
    (tmp_path / "t.yaml").write_text("include:\n" + "".join(f"  - {n}\n" for n in names) + ROOT)
    errors, elapsed = timed(load_errors, tmp_path / "t.yaml")
    assert any(f"more than {MAX_FILES} files" in e.message for e in errors)
    assert elapsed < BOUND_S + 1


# -- item 5: control characters in paths ----------------------------------------------------
@pytest.mark.parametrize("char", ["\\0", "\\a", "\\n"])
def test_hardening_control_characters_in_include_paths_refused(tmp_path, char):
    (tmp_path / "t.yaml").write_text(f'include: ["a{char}b.yaml"]\n' + ROOT)
    err = one_error(tmp_path / "t.yaml")
    assert (err.line, err.column) == (1, 11) and "control character" in err.message


def test_hardening_nul_in_the_tree_file_path_refused():
    err = one_error("trees/\0demo.yaml")
    assert "control character U+0000" in err.message and "\0" not in str(err)


# -- item 6: numbers too large ------------------------------------------------------------------
def test_hardening_4301_digit_integer_is_number_too_large():
    with pytest.raises(TreeLoadError) as info:
        load_string("blackboard:\n  x: " + "7" * 4301 + "\n" + ROOT, "t.yaml")
    (err,) = info.value.errors
    assert (err.line, err.column) == (2, 6) and "number too large" in err.message


def test_hardening_wait_with_400_zeros_is_number_too_large():
    with pytest.raises(TreeLoadError) as info:
        load_string("root: {wait: 1" + "0" * 400 + "}\n", "t.yaml")
    (err,) = info.value.errors
    assert (err.line, err.column) == (1, 14) and "number too large" in err.message


def test_hardening_bad_explicitly_tagged_values_are_positioned():
    for text in ("blackboard: {x: !!int abc}\n", "blackboard: {x: !!float abc}\n", "blackboard: {x: !!bool maybe}\n",
                 "blackboard: {x: !!timestamp soon}\n"):
        with pytest.raises(TreeLoadError) as info:
            load_string(text + ROOT, "t.yaml")
        (err,) = info.value.errors
        assert (err.line, err.column) == (1, 17) and "cannot be read as" in err.message, text


# -- item 7: control characters in the text ---------------------------------------------------
@pytest.mark.parametrize("char", ["\x07", "\x00", "\x1b"])
def test_hardening_control_characters_in_the_text_are_positioned(char):
    with pytest.raises(TreeLoadError) as info:
        load_string("root: {always_success: {}}\n# caf\u00e9 x" + char + "y\n", "t.yaml")
    (err,) = info.value.errors
    assert (err.line, err.column) == (2, 9) and "control characters are not allowed" in err.message


# -- item 8: YAML 1.2 core-schema floats ------------------------------------------------------
def test_hardening_yaml12_floats_are_numbers_and_ints_stay_ints():
    from bt_ros.yaml_source import parse

    data, _ = parse("a: 1e3\nb: 5e-1\nc: -2E+2\nd: .5\ne: 1.\nf: 12\ng: -7\nh: 089\ni: .inf\nj: 1_000\nk: 0x1F\n"
                    "l: 1.5e3\nm: -.5\nn: e3\no: 1e\np: '1e3'\n")
    assert data == {"a": 1000.0, "b": 0.5, "c": -200.0, "d": 0.5, "e": 1.0, "f": 12, "g": -7, "h": "089",
                    "i": float("inf"), "j": 1000, "k": 31, "l": 1500.0, "m": -0.5, "n": "e3", "o": "1e", "p": "1e3"}
    for key in "fgjk":
        assert type(data[key]) is int


def test_hardening_wait_5e_minus_1_is_half_a_second():
    tree = load_string("root: {wait: 5e-1}\n", "t.yaml")
    assert tree.root.seconds == 0.5
    tree = load_string("root: {timeout: {seconds: 1e3, child: {always_success: {}}}}\n", "t.yaml")
    assert tree.root.seconds == 1000.0
    with pytest.raises(TreeLoadError, match="expected a number"):
        load_string("root: {wait: '5e-1'}\n", "t.yaml")


# -- item 9: deadline, only TreeLoadError ----------------------------------------------------
def test_hardening_a_load_past_its_deadline_is_refused(tmp_path):
    leaves = "".join("    - always_success: {}\n" for _ in range(3000))
    (tmp_path / "t.yaml").write_text("root:\n  sequence:\n" + leaves)
    load_file(str(tmp_path / "t.yaml"))  # fine with the default 5 s
    err, elapsed = timed(one_error, tmp_path / "t.yaml", limits=LoadLimits(timeout_s=0.001))
    assert "loading took longer than 0.001 s" in err.message and err.line >= 1
    assert elapsed < 1.0


def test_hardening_the_deadline_is_not_swallowed_inside_a_state_machine():
    class Slow(type(default_registry())):  # the deadline passes while the state machine parses its states
        def get(self, kind):
            if kind == "always_success":
                time.sleep(0.3)
            return super().get(kind)

    registry = Slow(default_registry().specs())
    text = ("root:\n  state_machine:\n    initial: a\n    states:\n      a: {always_success: {}}\n"
            "      b: {always_success: {}}\n    transitions:\n      - {from: a, to: b, on: SUCCESS}\n"
            "      - {from: b, to: done, on: SUCCESS}\n    final: {done: SUCCESS}\n")
    load_string(text, "t.yaml", registry=registry)  # fine with the default 5 s
    with pytest.raises(TreeLoadError) as info:
        load_string(text, "t.yaml", registry=registry, limits=LoadLimits(timeout_s=0.2))
    (err,) = info.value.errors  # not also "state_machine could not be read"
    assert "loading took longer than 0.2 s" in err.message and err.line >= 1


def test_hardening_unexpected_exceptions_become_a_diagnostic():
    class Exploding(type(default_registry())):  # a broken registry: anything deep inside may fail
        def get(self, kind):
            raise RuntimeError("registry exploded")

    registry = Exploding()
    with pytest.raises(TreeLoadError) as info:
        load_string(ROOT, "t.yaml", registry=registry)
    (err,) = info.value.errors
    assert err.file == "t.yaml" and err.line == 1 and "RuntimeError" in err.message


def test_hardening_initial_blackboard_over_a_value_bound_is_positioned():
    with pytest.raises(TreeLoadError) as info:
        load_string("blackboard:\n  x: " + "[" * 150 + "]" * 150 + "\n" + ROOT, "t.yaml")
    (err,) = info.value.errors
    assert (err.line, err.column) == (2, 6) and "nested deeper than 100 levels" in err.message


def test_hardening_lone_surrogate_in_text_is_positioned():
    with pytest.raises(TreeLoadError) as info:
        load_string("root: {always_success: {}}\n# x\ud800\n", "t.yaml")
    (err,) = info.value.errors
    assert (err.line, err.column) == (2, 4) and "not valid Unicode" in err.message


def test_hardening_a_resolver_that_fails_is_reported_at_the_include(tmp_path):
    def resolver(path, base):
        raise OSError("resolver down")

    (tmp_path / "t.yaml").write_text("include: [x.yaml]\n" + ROOT)
    err = one_error(tmp_path / "t.yaml", resolve=resolver)
    assert (err.line, err.column) == (1, 11) and "resolver down" in err.message


# -- item 10: no disclosure ------------------------------------------------------------------------
SHADOW = ("root:$6$rootsalt$roothash:19000:0:99999:7:::\n"
          "alice:$6$salt$hash:19000:0:99999:7:::\n"
          "bob:$6$salt2$hash2:19000:0:99999:7:::\n")


@pytest.mark.parametrize("content", [SHADOW, "alice\x07bob\n", b"alice\xff\xfebob".decode("latin-1"), "alice: secret-token-1\nbob: [secret-token-2]\n", "- secret-token-3\n",
                                     "secret-token-4\n", "a: *secret_token_5\n", "a: !secret_token_6 x\n",
                                     "a: b: secret_token_7\n", "[secret_token_8, {\n"])
def test_hardening_non_tree_files_are_never_quoted(tmp_path, content):
    (tmp_path / "shadow").write_text(content)
    (tmp_path / "t.yaml").write_text("include: [shadow]\n" + ROOT)
    for path in (tmp_path / "t.yaml", tmp_path / "shadow"):
        errors = load_errors(path)
        text = "\n".join(str(e) for e in errors)
        for secret in ("alice", "bob", "salt", "hash", "secret", "$6$"):
            assert secret not in text, text
        assert len(errors) == 1


def test_hardening_a_non_tree_file_gets_one_error_naming_it(tmp_path):
    (tmp_path / "shadow").write_text(SHADOW)
    (tmp_path / "t.yaml").write_text("include: [shadow]\n" + ROOT)
    err = one_error(tmp_path / "t.yaml")
    assert err.file == str(tmp_path / "shadow") and err.line == 1
    assert "is not a bt_ros tree file" in err.message


def test_hardening_real_tree_files_keep_their_detailed_errors():
    with pytest.raises(TreeLoadError) as info:
        load_string("rot: {always_success: {}}\nroot: {always_success: {}}\n", "t.yaml")
    assert "unknown top-level key 'rot' (did you mean 'root'?)" in str(info.value)


# -- item 11: package:// may not leave its package ---------------------------------------------------
def test_hardening_package_url_cannot_escape_the_package(tmp_path):
    with pytest.raises(PackagePathError, match="leaves the package"):
        resolve_package_url("package://bt_ros/../../../../../../etc/passwd")
    with pytest.raises(PackagePathError, match="leaves the package"):
        resolve_package_url("package://bt_ros/trees/../../../etc/passwd")
    assert resolve_package_url("package://bt_ros/trees/../trees/demo.yaml").endswith("demo.yaml")
    (tmp_path / "t.yaml").write_text("include: [package://bt_ros/../../../../etc/passwd]\n" + ROOT)
    err = one_error(tmp_path / "t.yaml")
    assert (err.line, err.column) == (1, 11) and "leaves the package" in err.message


def test_hardening_package_symlink_out_of_the_share_dir_is_refused(tmp_path):
    share = package_share_dirs()[0]
    link = os.path.join(share, "trees", f"escape_{os.getpid()}.yaml")
    if not os.access(os.path.dirname(link), os.W_OK):
        pytest.skip("the bt_ros share directory is not writable here")
    (tmp_path / "outside.yaml").write_text(ROOT)
    os.symlink(tmp_path / "outside.yaml", link)
    try:
        with pytest.raises(PackagePathError, match="leaves the package"):
            resolve_package_url(f"package://bt_ros/trees/{os.path.basename(link)}")
    finally:
        os.unlink(link)


# -- item 12: allowed directories -----------------------------------------------------------------
def test_hardening_allowed_dirs_refuse_files_outside(tmp_path):
    inside, outside = tmp_path / "trees", tmp_path / "elsewhere"
    inside.mkdir()
    outside.mkdir()
    (outside / "lib.yaml").write_text("subtrees:\n  x: {always_success: {}}\n")
    (inside / "lib.yaml").write_text("subtrees:\n  y: {always_success: {}}\n")
    (inside / "ok.yaml").write_text("include: [lib.yaml]\nroot: {subtree: y}\n")
    (inside / "bad.yaml").write_text("include: [../elsewhere/lib.yaml]\nroot: {subtree: x}\n")
    os.symlink(outside / "lib.yaml", inside / "sneaky.yaml")
    (inside / "link.yaml").write_text("include: [sneaky.yaml]\nroot: {subtree: x}\n")
    (outside / "top.yaml").write_text(ROOT)
    limits = LoadLimits(allowed_dirs=(str(inside),))
    assert load_file(str(inside / "ok.yaml"), limits=limits) is not None
    for name in ("bad.yaml", "link.yaml"):
        errors = load_errors(inside / name, limits=limits)
        assert (errors[0].line, errors[0].column) == (1, 11), errors
        assert "is outside the directories trees may be read from (allowed_tree_dirs: " in errors[0].message
    err = one_error(outside / "top.yaml", limits=limits)
    assert err.file == str(outside / "top.yaml") and err.line == 1 and "is outside the directories" in err.message
    assert load_file(str(outside / "top.yaml")) is not None  # no limits: anywhere


def test_hardening_package_share_dirs_hold_the_shipped_trees():
    shares = package_share_dirs()
    assert shares and all(os.path.isabs(d) for d in shares)
    demo = os.path.realpath(os.path.join(TREES, "demo.yaml"))
    assert load_file(demo, limits=LoadLimits(allowed_dirs=shares)) is not None


# -- item 9 (CLI): every hostile file, one message, exit 1, bounded ----------------------------------
def _hostile_files(d) -> dict[str, str]:
    os.mkfifo(d / "pipe.yaml")
    (d / "shadow").write_text(SHADOW)
    files = {
        "fifo": "include: [pipe.yaml]\n" + ROOT,
        "devzero": "include: [/dev/zero]\n" + ROOT,
        "bomb": _alias_bomb(),
        "nul": 'include: ["a\\0b.yaml"]\n' + ROOT,
        "bigint": "blackboard: {x: " + "1" * 4301 + "}\n" + ROOT,
        "bigwait": "root: {wait: 1" + "0" * 400 + "}\n",
        "bell": ROOT + "# \x07\n",
        "shadow": "include: [shadow]\n" + ROOT,
        "escape": "include: [package://bt_ros/../../../../etc/passwd]\n" + ROOT,
        "proc": "include: [/proc/self/environ]\n" + ROOT,
    }
    for name, text in files.items():
        (d / f"{name}.yaml").write_text(text)
    with open(d / "huge.yaml", "wb") as f:
        f.truncate(4 * MAX_BYTES)
    return {**files, "huge": ""}


def test_hardening_cli_validate_refuses_every_hostile_file_within_the_bounds(tmp_path):
    names = _hostile_files(tmp_path)
    for name in names:
        start = time.monotonic()
        proc = subprocess.run(
            [sys.executable, "-c",
             # VmHWM is this process image's own peak RSS; getrusage's ru_maxrss would also
             # count the pytest process it was forked from (Linux keeps maxrss across exec).
             "import sys\n"
             "from bt_ros.cli import main\n"
             "code = main(sys.argv[1:])\n"
             "hwm = next(line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:'))\n"
             "print('MAXRSS', hwm, file=sys.stderr)\n"
             "sys.exit(code)\n",
             "validate", f"{name}.yaml"],
            cwd=tmp_path, capture_output=True, text=True, timeout=30)
        elapsed = time.monotonic() - start
        assert proc.returncode == 1, (name, proc.stdout, proc.stderr)
        lines = proc.stdout.strip().splitlines()
        assert len(lines) == 2 and lines[1] == f"{name}.yaml: INVALID (1 error)", (name, proc.stdout)
        assert "error:" in lines[0] and "Traceback" not in proc.stderr, (name, proc.stderr)
        for secret in ("alice", "$6$", "salt"):
            assert secret not in proc.stdout
        rss_kib = int(proc.stderr.split("MAXRSS")[-1])
        assert rss_kib < 200 * 1024, (name, rss_kib)
        assert elapsed < BOUND_S + 3, (name, elapsed)  # + interpreter start-up on a loaded machine


# -- item 13: fuzzing the project's own trees ---------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

TREE_FILES = sorted(os.path.join(folder, name) for folder, _, names in os.walk(TREES)
                    for name in names if name.endswith(".yaml"))
HOSTILE_SCALARS = ["1" * 4301, "1" + "0" * 400, "1e400", "-1e400", ".nan", "-.inf", "\x00", "'\\x00'", '"\\0"',
                   "*nowhere", "&a x", "*a", "!!python/object/apply:os.system ['true']", "!!int x", "!!float y",
                   "!!binary x", "!!set {a, b}", "!!omap [a: 1]", "!!timestamp z", "~", "[]", "{}", "''", "'",
                   '"', "[", "{", "|", ">", "? x", "<<: *a", "2**64", str(2**63), "-" + str(2**63 + 1), "0x" + "f" * 40,
                   "package://bt_ros/../../etc/passwd", "/dev/zero", "/proc/self/status", "a\x07b", "\x1b[31m",
                   "\ud800", "\ufeff", "\u2028", "1e3", "5e-1", ".5", "1.", "${x}", "{{x}}", "$(x)", "__class__"]
PUNCTUATION = list(":-[]{}&*!|>'\"#%@`,? \t\n\\") + ["\x00", "\x07", "\x85", "\ufeff", ": ", "- ", "<<: "]


@st.composite
def mutants(draw) -> tuple[str, str]:
    path = draw(st.sampled_from(TREE_FILES))
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    for _ in range(draw(st.integers(1, 4))):
        if not lines:
            lines = [""]
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "indent", "insert", "scalar"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap":
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "indent":
            change = draw(st.sampled_from([" ", "  ", "    ", "\t", "-1", "-2"]))
            lines[i] = lines[i][int(change[1:]):] if change.startswith("-") else change + lines[i]
        elif op == "insert":
            at = draw(st.integers(0, len(lines[i])))
            text = draw(st.one_of(st.sampled_from(PUNCTUATION), st.text(max_size=3)))
            lines[i] = lines[i][:at] + text + lines[i][at:]
        else:
            hostile = draw(st.sampled_from(HOSTILE_SCALARS))
            head, sep, _ = lines[i].partition(": ")
            lines[i] = head + ": " + hostile if sep else lines[i] + hostile
    return path, "\n".join(lines)


@settings(derandomize=True, max_examples=200, deadline=6000, database=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(mutants())
def test_hardening_fuzzed_project_trees_load_or_fail_with_positioned_errors(case):
    path, text = case
    try:
        tree = load_string(text, path)  # named as the original: its includes still resolve
    except TreeLoadError as exc:
        for d in exc.errors + exc.warnings:
            assert d.file and d.line >= 1, f"unpositioned diagnostic {d!r} for\n{text}"
    else:
        for d in tree.warnings:
            assert d.file and d.line >= 1, f"unpositioned warning {d!r} for\n{text}"
