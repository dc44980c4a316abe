"""Dead code: every function, class, method, property, variable and import of the project that nothing in the
project calls, found by vulture over the library's packages, generate.py, the benchmarks and the doc scripts
(`make lint`, CI). The tests are not scanned: a library function only a test calls is dead code too (an
oracle the tests need lives in tests/). Attributes are left out (the Blender side sets hundreds of bpy
properties that Blender reads); so are the names Blender, torch, pydantic and the entry points call by name,
listed in .ci/dead_code_allowlist.txt, each with a reason that names its caller and each keeping a finding
away (``allowlist_problems``). Exit 1 with one line per finding or allow-list problem, 0 when there is none."""

from __future__ import annotations

import fnmatch
import sys
from pathlib import Path

import vulture

ROOT = Path(__file__).resolve().parent.parent
PATHS = [
    "common",
    "bop",
    "models",
    "materials",
    "generator",
    "trainer",
    "blender_addon",
    "generate.py",
    "benchmarks",
    "docs",
]
DECORATORS = [
    "@field_validator",
    "@model_validator",
    "@model_serializer",
    "@field_serializer",
    "@pytest.fixture",
    "@property",
]


# who may call an allow-listed name by name: an entry's reason starts with one of them
CALLERS = ("Blender", "the Blender builders", "torch", "pydantic", "Python", "an entry point")


def _entries(path: Path) -> list[tuple[str, str]]:
    """(name pattern, reason) of each line of the allow-list file that names something (before its ``#``)."""
    out = []
    for line in path.read_text().splitlines():
        name, _, reason = line.partition("#")
        if name.strip():
            out.append((name.strip(), reason.strip()))
    return out


def allowlist(path: Path) -> list[str]:
    """The names (glob patterns) of the allow-list file, one a line before any ``#`` comment."""
    return [name for name, _ in _entries(path)]


def _unused(root: Path, ignore: list[str]) -> list:
    """vulture's unused items (attributes left out) under ``root``'s scanned paths, ``ignore`` names aside."""
    v = vulture.Vulture(ignore_names=ignore, ignore_decorators=DECORATORS)
    v.scavenge([str(root / p) for p in PATHS if (root / p).exists()])
    return [item for item in v.get_unused_code(min_confidence=60) if item.typ != "attribute"]


def findings(root: Path = ROOT) -> list[str]:
    """``file:line: unused KIND 'name'`` for each piece of dead code under ``root``, sorted."""
    out = []
    for item in _unused(root, allowlist(root / ".ci" / "dead_code_allowlist.txt")):
        rel = Path(item.filename).resolve().relative_to(root)
        out.append(f"{rel}:{item.first_lineno}: unused {item.typ} {item.name!r}")
    return sorted(out)


def allowlist_problems(root: Path = ROOT) -> list[str]:
    """One line per allow-list entry that is not a name called from outside the project: an entry that keeps
    no finding of a scan without the allow-list away (nothing in the library needs it: what it named is gone,
    or it is a test's name), or whose reason does not start with who calls it (``CALLERS``; a test is not
    one). In file order."""
    names = {item.name for item in _unused(root, [])}
    out = []
    for name, reason in _entries(root / ".ci" / "dead_code_allowlist.txt"):
        if not fnmatch.filter(names, name):
            out.append(f".ci/dead_code_allowlist.txt: {name!r} keeps no finding away")
        elif not reason.startswith(CALLERS):
            out.append(f".ci/dead_code_allowlist.txt: {name!r} has no reason naming its caller {CALLERS}")
    return out


if __name__ == "__main__":
    found = findings() + allowlist_problems()
    for line in found:
        print(line)
    print(f"dead code: {len(found)} finding(s)" if found else "dead code: none")
    sys.exit(1 if found else 0)
