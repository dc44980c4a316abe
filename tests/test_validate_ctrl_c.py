"""A Ctrl-C at any moment of `validate --workers 2` ends it within seconds with exit 130.

It used to be lost now and then (the run went on to the end and exited 0, or stopped only seconds later): the
KeyboardInterrupt that Python's handler raises at an arbitrary point of the parent landed inside code that
swallows exceptions, an import that catches BaseException (trimesh's optional imports, at the first PLY) or a
Cython module patching collections.abc ("Exception ignored in: <module 'collections.abc'>"). The CLI's
StickySignals records the signal, so it is raised again at the next known point (common/pool_signals.py).

The moments are counted from when the CLI has installed its handlers (its SIGTERM handler shows in
/proc/PID/status; before that, in Python's own start-up, a Ctrl-C is CPython's to handle) and cover the imports,
the pixel-convention sample, the start of the pool and the workers' chunks.
"""

from __future__ import annotations

import os
import shutil
import signal
import time
from pathlib import Path

import pytest
from cli_runner import ROOT, validate_in_a_terminal

FIXTURE = ROOT / "tests" / "fixtures" / "blenderproc_primitives"
DELAYS = [
    0.0,
    0.02,
    0.05,
    0.1,
    0.15,
    0.2,
    0.3,
    0.4,
    0.5,
    0.6,
    0.7,
    0.8,
    0.9,
    1.0,
    1.2,
    1.4,
    1.7,
    2.0,
    2.5,
    3.0,
]

pytestmark = [
    pytest.mark.slow,  # 20 real processes interrupted: `make test` only
    pytest.mark.skipif(
        not Path("/proc/self/status").is_file() or not hasattr(os, "killpg"),
        reason="reads the child's signal handlers in /proc and signals its process group",
    ),
]


@pytest.fixture(scope="module")
def ds(tmp_path_factory):
    """The BlenderProc fixture's scene 12 times (hard links: 48 images, far longer than the latest signal)."""
    root = tmp_path_factory.mktemp("ctrl_c") / "ds"
    shutil.copytree(FIXTURE, root)
    sd = root / "train_pbr" / "000000"
    for s in range(1, 12):
        for f in sd.rglob("*"):
            if f.is_file():
                g = root / "train_pbr" / f"{s:06d}" / f.relative_to(sd)
                g.parent.mkdir(parents=True, exist_ok=True)
                os.link(f, g)
    return root


def _catches_sigterm(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    cgt = next((ln.split()[1] for ln in status.splitlines() if ln.startswith("SigCgt:")), "0")
    return bool(int(cgt, 16) & (1 << (signal.SIGTERM - 1)))


@pytest.mark.parametrize("delay", DELAYS)
def test_ctrl_c_at_any_moment_stops_validate_workers(ds, tmp_path, delay):
    report = tmp_path / "r.json"
    p = validate_in_a_terminal(ds, report)
    try:
        t0 = time.perf_counter()
        while not _catches_sigterm(p.pid) and p.poll() is None and time.perf_counter() - t0 < 60:
            time.sleep(0.002)
        time.sleep(delay)
        assert p.poll() is None, "validate ended before the signal"
        t = time.perf_counter()
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
        took = time.perf_counter() - t
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
    # 130 from the CLI, or death by SIGINT after the CLI's message: when the KeyboardInterrupt went through
    # C code that runs Python source (PyRun_String, as Cython's module patching does), CPython 3.11 remembers it
    # as unhandled and, for `python -m`, ends the process by SIGINT after sys.exit(130). A shell reports both as
    # the interrupt status 128 + 2.
    assert p.returncode in (128 + signal.SIGINT, -signal.SIGINT), err[-3000:]
    assert took < 10, f"{took:.1f} s to stop\n{err[-3000:]}"
    assert "interrupted (SIGINT); nothing written is lost" in err, err
    # the only tracebacks allowed are those Python prints as "Exception ignored in ...": a module that swallowed
    # the KeyboardInterrupt, or a finalizer of an object it cut short (imageio's PillowPlugin.__del__)
    assert err.count("Traceback") == err.count("Exception ignored"), err[-3000:]
    assert not report.exists()
