"""Wall time and peak memory of the test suite: `make test` / `make test-fast` as a user runs them.

Runs pytest in a child process (the tests' own guard in tests/conftest.py logs every test phase's peak RSS,
the largest single process among pytest and everything it started), samples the whole process tree here as
well, and prints: wall seconds, the peak RSS of any one process, the peak of the tree's sum, the slowest test
phases and the hungriest ones.

    python benchmarks/test_suite_resources.py                 # the full suite (make test)
    python benchmarks/test_suite_resources.py -m "not slow"   # the fast tier (make test-fast)
    python benchmarks/test_suite_resources.py --root /tmp/old_clone   # another checkout, same interpreter
    python benchmarks/test_suite_resources.py -- -n 2 --dist loadfile  # extra pytest arguments
    python benchmarks/test_suite_resources.py --write-durations tests/durations.json -- -n 2 --dist loadfile \
        --no-loadscope-reorder                                  # refresh the test files' seconds (below)

tests/durations.json holds each test file's seconds (every phase of every test summed): under pytest-xdist the
suite's conftest hands the files to the workers longest first, so that one long file does not start last and
keep one worker busy while the other idles. Refresh it after adding or slowing down a test file.

Installs are not part of the figure: run it inside a made venv (`make venv`). Quote ratios only between runs
made back to back on the same machine.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil


def _tree_rss(p: psutil.Process) -> tuple[float, float, str]:
    """(largest single process MB, sum MB, name of the largest) over ``p`` and its descendants."""
    procs = [p]
    try:
        procs += p.children(recursive=True)
    except psutil.Error:
        pass
    best, total, name = 0.0, 0.0, ""
    for q in procs:
        try:
            mb = q.memory_info().rss / 2**20
        except psutil.Error:
            continue
        total += mb
        if mb > best:
            try:
                best, name = mb, " ".join(q.cmdline()[:5])
            except psutil.Error:
                best = mb
    return best, total, name


def file_seconds(rows: list[dict]) -> dict[str, float]:
    """Each test file's seconds: every phase (setup, call, teardown) of each of its tests, summed."""
    out: dict[str, float] = {}
    for r in rows:
        f = r["test"].split("::")[0]
        out[f] = out.get(f, 0.0) + float(r["seconds"])
    return {f: round(v, 1) for f, v in out.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    ap.add_argument("-m", dest="marker", default=None, help='pytest -m expression, e.g. "not slow"')
    ap.add_argument(
        "--root",
        type=Path,
        default=Path(__file__).resolve().parent.parent,
        help="the checkout whose tests/ run (default: this one)",
    )
    ap.add_argument("--top", type=int, default=15, help="how many of the slowest / largest phases to list")
    ap.add_argument(
        "--log", type=Path, default=None, help="keep every test phase's seconds and peak MB here (JSON lines)"
    )
    ap.add_argument(
        "--write-durations",
        type=Path,
        default=None,
        help="write each test file's seconds (all phases summed) here as JSON (tests/durations.json)",
    )
    ap.add_argument(
        "pytest_args", nargs="*", help="more pytest arguments after --, e.g. -- -n 2 --dist loadfile"
    )
    a = ap.parse_args(argv)

    log = a.log.resolve() if a.log else Path(tempfile.mkstemp(prefix="rss_", suffix=".jsonl")[1])
    log.write_text("")
    env = dict(os.environ, STRAWBERRY_TEST_RSS_LOG=str(log))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests"]
    if a.marker:
        cmd[4:4] = ["-m", a.marker]
    cmd[4:4] = a.pytest_args
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=a.root, env=env, stdin=subprocess.DEVNULL)
    ps = psutil.Process(proc.pid)
    peak = {"one": 0.0, "sum": 0.0, "name": ""}
    stop = threading.Event()

    def sample():
        while not stop.wait(0.2):
            one, tot, name = _tree_rss(ps)
            if one > peak["one"]:
                peak["one"], peak["name"] = one, name
            peak["sum"] = max(peak["sum"], tot)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    rc = proc.wait()
    wall = time.perf_counter() - t0
    stop.set()
    th.join()

    rows = [json.loads(line) for line in log.read_text().splitlines() if line.strip()]
    if not a.log:
        log.unlink()
    if a.write_durations:
        a.write_durations.write_text(json.dumps(file_seconds(rows), indent=1, sort_keys=True) + "\n")
        print(f"wrote the seconds of {len(file_seconds(rows))} test files to {a.write_durations}")
    print(f"\ntest suite: {' '.join(cmd[3:])} in {a.root}")
    print(f"exit {rc}, wall {wall:.1f} s, {len({r['test'] for r in rows})} tests")
    print(
        f"peak RSS of one process {peak['one']:.0f} MB ({peak['name']}); of the process tree {peak['sum']:.0f} MB"
    )
    print(f"cpu count {os.cpu_count()}, load average at the end {os.getloadavg()[0]:.2f}")
    print(f"\nslowest {a.top} test phases (s):")
    for r in sorted(rows, key=lambda r: -r["seconds"])[: a.top]:
        print(f"  {r['seconds']:7.1f}  {r['phase']:8s} {r['test']}")
    print(f"\nlargest {a.top} test phases (MB, one process):")
    seen = set()
    for r in sorted(rows, key=lambda r: -r["peak_mb"]):
        if r["test"] in seen:
            continue
        seen.add(r["test"])
        print(f"  {r['peak_mb']:7.0f}  {r['phase']:8s} {r['test']}  [{r['process'][:60]}]")
        if len(seen) >= a.top:
            break
    return rc


if __name__ == "__main__":
    sys.exit(main())
