"""The suite's own scheduling (tests/conftest.py): under pytest-xdist the test files go to the workers longest
first, from tests/durations.json, so a long file does not start last and keep one worker busy alone."""

import json
import re
from types import SimpleNamespace

import conftest
from cli_runner import ROOT


def _items(*nodeids):
    return [SimpleNamespace(nodeid=n) for n in nodeids]


def test_files_go_longest_first_and_keep_their_own_order():
    items = _items("tests/a.py::t1", "tests/b.py::t1", "tests/a.py::t2", "tests/c.py::t1", "tests/b.py::t2")
    got = [i.nodeid for i in conftest.order_by_file_seconds(items, {"tests/a.py": 1.0, "tests/b.py": 50.0})]
    # c (not in the file: a new file of unknown cost goes first), then b (50 s), then a (1 s)
    assert got == ["tests/c.py::t1", "tests/b.py::t1", "tests/b.py::t2", "tests/a.py::t1", "tests/a.py::t2"]
    # a new file goes first even when every known one is longer than any figure it could have had
    new = _items("tests/old.py::t1", "tests/new.py::t1")
    got = [i.nodeid for i in conftest.order_by_file_seconds(new, {"tests/old.py": 1000.0})]
    assert got == ["tests/new.py::t1", "tests/old.py::t1"]
    same = {"tests/a.py": 5.0, "tests/b.py": 5.0, "tests/c.py": 5.0}  # ties: the collection's file order
    assert [i.nodeid for i in conftest.order_by_file_seconds(items, same)][:2] == [
        "tests/a.py::t1",
        "tests/a.py::t2",
    ]


def test_durations_file_names_existing_test_files_with_seconds():
    seconds = json.loads(conftest.DURATIONS.read_text())
    assert seconds and all(isinstance(v, (int, float)) and v >= 0 for v in seconds.values())
    missing = [f for f in seconds if not (ROOT / f).is_file()]
    assert not missing, (
        f"{conftest.DURATIONS}: no such test files {missing} (refresh it, docs/development.md)"
    )


def test_make_test_keeps_the_order_for_the_loadfile_scheduler():
    # without --no-loadscope-reorder xdist re-sorts the files by their number of tests, and the single long
    # tests (the trainer demo, the GPU script's dry run) start last again
    make = (ROOT / "Makefile").read_text()
    for target in ("test:", "test-fast:"):
        rule = make.split(f"\n{target}", 1)[1].split("\n\n", 1)[0]
        assert "--dist loadfile --no-loadscope-reorder" in rule, target


def test_make_test_recipes_and_install_split_the_suite_and_ci_runs_all_three():
    """`make test`, `make test-recipes` and `make test-install` select by the `recipe` and `install` markers:
    a test is in exactly one of them, and .ci/run runs all three, so CI still runs every test."""
    make = (ROOT / "Makefile").read_text()
    targets = ("test", "test-recipes", "test-install")
    exprs = {}
    for t in targets:
        rule = make.split(f"\n{t}:", 1)[1].split("\n\n", 1)[0].replace("\\\n", " ")
        found = re.findall(r'\s-m (?:"([^"]+)"|(?!pytest)(\w+))', rule)
        assert found, f"make {t} selects by no marker"
        exprs[t] = found[-1][0] or found[-1][1]
    for marks in (
        {"install": False, "recipe": False},
        {"install": True, "recipe": False},
        {"install": False, "recipe": True},
    ):
        chosen = [t for t in targets if eval(exprs[t], {}, marks)]  # pytest's -m grammar is Python's here
        assert len(chosen) == 1, (marks, chosen, exprs)
    both = [
        p.name
        for p in (ROOT / "tests").glob("test_*.py")
        if p.name != "test_suite_order.py"
        and {"mark.install", "mark.recipe"} <= set(re.findall(r"mark\.\w+", p.read_text()))
    ]
    assert not both, f"marked install and recipe: {both}"
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert all(f"make {t}" in ci for t in targets)


def test_every_file_that_builds_a_fresh_environment_marks_it_install():
    builds = re.compile(r'"-m", "venv"|"try-repo"|action\.yml')
    for p in sorted((ROOT / "tests").glob("test_*.py")):
        text = p.read_text()
        if p.name != "test_suite_order.py" and builds.search(text):
            assert "pytest.mark.install" in text, f"{p.name} builds an environment: mark it install"
