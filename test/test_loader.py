"""The YAML loader: valid files build the right tree; every kind of mistake is
reported with file:line:column and the node's path, all of them at once."""
from __future__ import annotations

import os
import textwrap

import pytest

from bt_ros import SUCCESS, TreeLoadError, load_file, load_string
from bt_ros.composites import Fallback, Parallel, Sequence


def load(text: str, **kw):
    return load_string(textwrap.dedent(text), filename="t.yaml", **kw)


def errors_of(text: str) -> list[str]:
    with pytest.raises(TreeLoadError) as info:
        load(text)
    return [str(d) for d in info.value.errors]


def one_error(text: str) -> str:
    errs = errors_of(text)
    assert len(errs) == 1, errs
    return errs[0]


# -- valid files -----------------------------------------------------------------
def test_a_control_takes_a_list_or_a_mapping_with_children():
    tree = load("""
        root:
          sequence:
            name: main
            children:
              - fallback: [{always_failure: {}}, {always_success: {}}]
              - parallel: {success_threshold: 1, children: [{always_success: {}}, {wait: 1}]}
    """)
    assert isinstance(tree.root, Sequence)
    assert [n.path for n in tree.nodes] == [
        "main",
        "main/fallback_0",
        "main/fallback_0/always_failure_0",
        "main/fallback_0/always_success_1",
        "main/parallel_1",
        "main/parallel_1/always_success_0",
        "main/parallel_1/wait_1",
    ]
    assert isinstance(tree.nodes[1], Fallback) and isinstance(tree.nodes[4], Parallel)


def test_unnamed_root_and_decorator_children_are_named_after_their_kind():
    tree = load("root: {inverter: {child: {always_failure: {}}}}")
    assert [n.path for n in tree.nodes] == ["inverter", "inverter/always_failure"]


def test_selector_is_an_alias_of_fallback():
    tree = load("root: {selector: [{always_success: {}}]}")
    assert isinstance(tree.root, Fallback)


def test_a_leaf_with_one_required_field_has_a_short_form():
    tree = load("""
        blackboard: {x: 2}
        root: {sequence: [{check: "x > 1"}, {wait: 0}, {log: "x is ${x}"}]}
    """)
    tree.bind()
    assert tree.tick() is SUCCESS


def test_a_leaf_without_fields_may_be_written_with_an_empty_body():
    tree = load("root: {sequence: [{always_success: }, {always_success: {}}]}")
    assert len(tree.nodes) == 3


def test_subtrees_are_copied_at_each_use_and_named_after_the_subtree():
    tree = load("""
        subtrees:
          step: {sequence: [{always_success: {}}]}
        root:
          sequence:
            name: main
            children:
              - subtree: step
              - subtree: {tree: step, name: again}
    """)
    paths = [n.path for n in tree.nodes]
    assert paths == ["main", "main/step", "main/step/always_success_0", "main/again", "main/again/always_success_0"]
    assert tree.nodes[1] is not tree.nodes[3]


def test_blackboard_values_come_from_the_file():
    tree = load("""
        blackboard: {battery: 0.5, names: [a, b], pose: {x: 1.0}}
        root: {check: "battery > 0.2 and len(names) == 2 and pose.x == 1.0"}
    """)
    tree.bind()
    assert tree.blackboard.data == {"battery": 0.5, "names": ["a", "b"], "pose": {"x": 1.0}}
    assert type(tree.blackboard.data["pose"]) is dict
    assert tree.tick() is SUCCESS


def test_includes_make_subtrees_of_other_files_available(tmp_path):
    (tmp_path / "lib").mkdir()
    (tmp_path / "lib" / "common.yaml").write_text(textwrap.dedent("""
        blackboard: {speed: 1.0, shared: 1}
        subtrees:
          go: {check: "speed > 0"}
    """))
    main = tmp_path / "main.yaml"
    main.write_text(textwrap.dedent("""
        include: [lib/common.yaml]
        blackboard: {shared: 2}
        root: {subtree: go}
    """))
    tree = load_file(str(main))
    tree.bind()
    assert tree.blackboard.data == {"speed": 1.0, "shared": 2}  # the including file wins
    assert tree.tick() is SUCCESS


# -- errors ---------------------------------------------------------------------------
def test_an_unknown_kind_is_reported_with_its_position_and_a_suggestion():
    err = one_error("""
        root:
          sequence:
            - always_sucess: {}
    """)
    assert err.startswith("t.yaml:4:7: error: [sequence] unknown node kind 'always_sucess'")
    assert "did you mean 'always_success'" in err


def test_an_unknown_field_is_reported_with_a_suggestion():
    err = one_error("root: {retry: {attemps: 2, attempts: 1, child: {always_success: {}}}}")
    assert "t.yaml:1:16: error: [retry] retry has no field 'attemps' (did you mean 'attempts'?)" in err


def test_a_missing_required_field_is_reported():
    err = one_error("root: {timeout: {child: {always_success: {}}}}")
    assert "[timeout] timeout needs 'seconds'" in err


@pytest.mark.parametrize(
    "body, problem",
    [
        ("{wait: {seconds: fast}}", "'seconds': expected a number, got a string ('fast')"),
        ("{wait: {seconds: -1}}", "'seconds': must be at least 0, got -1"),
        ("{repeat: {count: 0, child: {always_success: {}}}}", "'count': must be at least 1 or -1, got 0"),
        ("{repeat: {count: 1.5, child: {always_success: {}}}}", "'count': expected a whole number"),
        ("{retry: {attempts: true, child: {always_success: {}}}}", "'attempts': expected a whole number, got a boolean"),
        ("{status_queue: {queue: [RUNNING, DONE]}}", "'queue': 'DONE' is not a status"),
        ("{log: {message: hi, level: loud}}", "'level': 'loud' is not one of"),
        ("{set: {values: {1x: '1'}}}", "'1x' is not a valid blackboard key"),
        ("{check: {expr: [1, 2]}}", "'expr': expected an expression (a string), got a list"),
    ],
)
def test_a_mistyped_field_is_reported(body, problem):
    assert problem in one_error(f"root: {body}")


def test_a_decorator_needs_exactly_one_child():
    assert "inverter needs 'child:'" in one_error("root: {inverter: {}}")
    err = one_error("root: {inverter: {children: [{always_success: {}}, {always_success: {}}]}}")
    assert "takes exactly one child under 'child:', got 'children' with 2 entries" in err
    assert "is a decorator" in one_error("root: {inverter: [{always_success: {}}]}")


def test_a_control_needs_at_least_one_child():
    assert "non-empty list" in one_error("root: {sequence: []}")
    assert "needs 'children:'" in one_error("root: {sequence: {name: x}}")


def test_a_leaf_takes_no_children():
    assert "check is a leaf and takes no children" in one_error("root: {check: {expr: '1', children: []}}")


def test_parallel_thresholds_that_cannot_work_are_load_errors():
    two = "children: [{always_success: {}}, {always_success: {}}]"
    assert "success_threshold 3 is out of range for 2 children" in one_error(f"root: {{parallel: {{success_threshold: 3, {two}}}}}")
    assert "failure_threshold 0 is out of range" in one_error(f"root: {{parallel: {{failure_threshold: 0, {two}}}}}")
    assert "can both stay unmet" in one_error(f"root: {{parallel: {{success_threshold: 2, failure_threshold: 2, {two}}}}}")
    assert "can both stay unmet" in one_error(f"root: {{parallel: {{success_threshold: -1, failure_threshold: -1, {two}}}}}")
    load(f"root: {{parallel: {{success_threshold: -1, failure_threshold: 1, {two}}}}}")
    load(f"root: {{parallel: {{success_threshold: 1, failure_threshold: -1, {two}}}}}")


def test_expression_errors_point_into_the_expression():
    err = one_error('root: {check: {expr: "x > foo(1)"}}')
    assert err.startswith("t.yaml:1:27: error: [check] 'expr': unknown function 'foo'")  # at "foo"
    assert "__import__" not in err
    assert "is not allowed" in one_error("""root: {check: {expr: "__import__('os').system('ls')"}}""")
    assert "'__class__'" in one_error('root: {check: {expr: "().__class__"}}')


def test_an_unknown_subtree_is_reported_with_the_defined_ones():
    err = one_error("""
        subtrees: {open_door: {always_success: {}}}
        root: {subtree: open_dor}
    """)
    assert "unknown subtree 'open_dor' (did you mean 'open_door'?) (defined: open_door)" in err


def test_a_subtree_cycle_is_an_error_not_a_recursion():
    err = one_error("""
        subtrees:
          a: {sequence: [{subtree: b}]}
          b: {sequence: [{subtree: a}]}
        root: {subtree: a}
    """)
    assert "subtree cycle: a -> b -> a" in err or "subtree cycle: b -> a -> b" in err


def test_an_include_cycle_is_an_error(tmp_path):
    (tmp_path / "a.yaml").write_text("include: [b.yaml]\nroot: {always_success: {}}\n")
    (tmp_path / "b.yaml").write_text("include: [a.yaml]\n")
    with pytest.raises(TreeLoadError) as info:
        load_file(str(tmp_path / "a.yaml"))
    (err,) = info.value.errors
    assert "include cycle: a.yaml -> b.yaml -> a.yaml" in err.message
    assert err.file.endswith("b.yaml") and err.line == 1


def test_a_missing_include_is_reported_where_it_is_named(tmp_path):
    (tmp_path / "a.yaml").write_text("include:\n  - nothere.yaml\nroot: {always_success: {}}\n")
    with pytest.raises(TreeLoadError) as info:
        load_file(str(tmp_path / "a.yaml"))
    (err,) = info.value.errors
    assert err.line == 2 and "file not found" in err.message


def test_siblings_may_not_share_a_name():
    err = one_error("root: {sequence: [{check: {name: a, expr: '1'}}, {check: {name: a, expr: '1'}}]}")
    assert "two children of 'sequence' are named 'a'" in err


def test_names_may_not_contain_path_separators():
    assert "may not contain '/'" in one_error("root: {check: {name: a/b, expr: '1'}}")


def test_duplicate_yaml_keys_are_errors():
    err = one_error("root:\n  check: {expr: '1', expr: '2'}\n")
    assert err.startswith("t.yaml:2:22: error:") and "duplicate key 'expr'" in err


def test_yaml_tags_that_build_python_objects_are_refused():
    err = one_error("root: !!python/object/apply:os.system ['echo hi']\n")
    assert "is not allowed in tree files" in err


def test_invalid_yaml_is_reported_with_its_line():
    err = one_error("root:\n  sequence: [\n")
    assert err.startswith("t.yaml:3:") and "invalid YAML" in err


@pytest.mark.parametrize(
    "text, problem",
    [
        ("", "the file is empty"),
        ("- a\n- b\n", "a tree file is a mapping"),
        ("blackboard: {}\n", "missing 'root:'"),
        ("rot: {always_success: {}}\nroot: {always_success: {}}\n", "unknown top-level key 'rot' (did you mean 'root'?)"),
        ("blackboard: [1]\nroot: {always_success: {}}\n", "'blackboard' must be a mapping"),
        ("root: {sequence: [always_success]}\n", "must be written as a mapping"),
        ("root: {always_success: {}, name: x}\n", "options such as name/children/child go inside"),
        ("root: 42\n", "expected a node"),
    ],
)
def test_malformed_files_get_a_clear_error(text, problem):
    assert problem in one_error(text)


def test_every_error_in_a_file_is_reported_not_only_the_first():
    errs = errors_of("""
        subtrees:
          broken: {sequence: [{sett: {}}]}
        root:
          sequence:
            - chek: {expr: "1"}
            - wait: {seconds: x}
            - retry: {child: {always_success: {}}}
            - subtree: nothere
    """)
    assert len(errs) == 5, errs
    assert [e.split(":")[1] for e in errs] == ["3", "6", "7", "8", "9"]


def test_a_broken_subtree_used_twice_is_reported_once():
    errs = errors_of("""
        subtrees:
          s: {chek: {}}
        root: {sequence: [{subtree: s}, {subtree: s}]}
    """)
    assert len(errs) == 1 and "unknown node kind 'chek'" in errs[0]


def test_the_error_message_lists_every_problem():
    with pytest.raises(TreeLoadError) as info:
        load("root: {sequence: [{chek: {}}, {wiat: 1}]}")
    text = str(info.value)
    assert text.startswith("2 errors in tree:")
    assert "t.yaml:1:20" in text and "t.yaml:1:32" in text


def test_reading_a_name_nothing_provides_is_a_warning_with_a_suggestion():
    tree = load("""
        blackboard: {battery: 1.0}
        root: {check: "batery > 0.2"}
    """)
    (warning,) = tree.warnings
    assert warning.severity == "warning"
    assert "reads 'batery'" in warning.message and "did you mean 'battery'" in warning.message


def test_names_written_by_set_do_not_warn():
    tree = load("root: {sequence: [{set: {values: {n: 1}}}, {check: 'n == 1'}]}")
    assert tree.warnings == []


def test_deep_nesting_is_refused_without_a_crash():
    depth = 400
    text = "root: " + "{inverter: {child: " * depth + "{always_success: {}}" + "}}" * depth
    assert any("nested deeper" in e or "too deep" in e for e in errors_of(text))


def test_an_alias_bomb_is_bounded():
    lines = ['a0: &a0 {always_success: {}}']
    for i in range(1, 20):
        lines.append(f"a{i}: &a{i} {{sequence: [*a{i-1}, *a{i-1}]}}")
    text = "blackboard:\n  dummy: 1\nsubtrees:\n" + "\n".join("  " + line for line in lines) + "\nroot: *a19\n"
    errs = errors_of(text)
    assert any("more than 100000 nodes" in e or "expand the file to more than" in e for e in errs)


def test_example_trees_in_the_repository_are_valid():
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    found = 0
    for folder, _, files in os.walk(os.path.join(here, "trees")):
        for name in files:
            if name.endswith(".yaml") and name != "bad.yaml":  # bad.yaml is the README's invalid sample
                path = os.path.join(folder, name)
                load_file(path, library=True)  # raises on any error
                found += 1
    assert found >= 8


def test_a_library_file_without_root_validates_its_subtrees(tmp_path):
    lib = tmp_path / "lib.yaml"
    lib.write_text("subtrees:\n  a: {always_success: {}}\n")
    assert load_file(str(lib), library=True) is None
    lib.write_text("subtrees:\n  a: {chek: {}}\n")
    with pytest.raises(TreeLoadError, match="unknown node kind 'chek'"):
        load_file(str(lib), library=True)
    with pytest.raises(TreeLoadError, match="missing 'root:'"):
        lib.write_text("subtrees:\n  a: {always_success: {}}\n")
        load_file(str(lib))
