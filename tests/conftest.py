"""Suite-wide fixtures and guards.

Memory guard: a thread samples the resident memory of this pytest process and of every process it started
(renders in subprocesses, worker pools) while each test runs. A test whose largest single process passes the
budget fails with its figure, so the suite stays runnable on an 8 GB laptop. The budget is
``STRAWBERRY_TEST_RSS_BUDGET_MB`` (default 4096); ``STRAWBERRY_TEST_RSS_LOG=path`` writes every test's
peak (MB) and duration (s) as JSON lines, which ``benchmarks/test_suite_resources.py`` reads.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import threading
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs two pytest workers on two cores: one BLAS/OpenMP thread each (torch, numpy), or the
    # trainer's tests spin four threads on two cores and take twice as long. Renders keep Cycles' own threads.
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

try:
    import psutil
except ImportError:  # the base-install test runs the suite's helpers without the dev extra
    psutil = None

BUDGET_MB = float(os.environ.get("STRAWBERRY_TEST_RSS_BUDGET_MB", "4096"))
RSS_LOG = os.environ.get("STRAWBERRY_TEST_RSS_LOG")
_SAMPLE_S = 0.1


class _PeakSampler:
    """Largest RSS of one process (this one or any descendant) seen between start() and stop()."""

    def __init__(self) -> None:
        self._me = psutil.Process()
        self._stop = threading.Event()
        self.peak_mb = 0.0
        self.peak_name = ""

    def _sample(self) -> None:
        procs = [self._me]
        try:
            procs += self._me.children(recursive=True)
        except psutil.Error:
            pass
        for p in procs:
            try:
                mb = p.memory_info().rss / 2**20
                if mb > self.peak_mb:
                    self.peak_mb, self.peak_name = mb, " ".join(p.cmdline()[:4]) or p.name()
            except psutil.Error:
                continue

    def _run(self) -> None:
        while not self._stop.wait(_SAMPLE_S):
            self._sample()

    def __enter__(self) -> _PeakSampler:
        self._sample()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()


def _record(item, phase: str, s: _PeakSampler, seconds: float) -> None:
    """The phase's peak into the item's user_properties and, with STRAWBERRY_TEST_RSS_LOG, one JSON line."""
    peaks = dict(item.user_properties).get("peak_rss_mb", 0.0)
    item.user_properties[:] = [p for p in item.user_properties if p[0] != "peak_rss_mb"]
    item.user_properties.append(("peak_rss_mb", max(peaks, round(s.peak_mb, 1))))
    if RSS_LOG:
        with open(RSS_LOG, "a") as f:
            f.write(
                json.dumps(
                    {
                        "test": item.nodeid,
                        "phase": phase,
                        "peak_mb": round(s.peak_mb, 1),
                        "process": s.peak_name,
                        "seconds": round(seconds, 2),
                    }
                )
                + "\n"
            )


def _guarded(item, phase):
    """Run one phase (setup, call, teardown) under the sampler; fail it when a process passed the budget. The
    phase is logged whatever its outcome (a skipped or failed phase took its time too)."""
    if psutil is None:
        return (yield)
    t0 = time.perf_counter()
    s = _PeakSampler()
    try:
        with s:
            result = yield
    finally:
        _record(item, phase, s, time.perf_counter() - t0)
    if s.peak_mb > BUDGET_MB:
        pytest.fail(
            f"memory budget: a process peaked at {s.peak_mb:.0f} MB during {phase} ({s.peak_name}); "
            f"budget {BUDGET_MB:.0f} MB (STRAWBERRY_TEST_RSS_BUDGET_MB)",
            pytrace=False,
        )
    return result


@pytest.hookimpl(wrapper=True)
def pytest_runtest_setup(item):
    return (yield from _guarded(item, "setup"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_call(item):
    return (yield from _guarded(item, "call"))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_teardown(item, nextitem):
    return (yield from _guarded(item, "teardown"))


DURATIONS = Path(__file__).with_name("durations.json")  # refreshed by benchmarks/test_suite_resources.py


def order_by_file_seconds(items: list, seconds: dict[str, float]) -> list:
    """The items with their files longest first (each file's tests in their own order): pytest-xdist's loadfile
    hands files out in this order (with --no-loadscope-reorder), so the long ones do not start last. A file
    that ``seconds`` does not know yet (a new one) goes before all others: its cost is unknown, and a light
    file started first costs the suite nothing while a heavy one started last keeps one worker busy alone."""
    first = {}
    for i, it in enumerate(items):
        first.setdefault(it.nodeid.split("::")[0], i)

    def key(it):
        f = it.nodeid.split("::")[0]
        return (f in seconds, -seconds.get(f, 0.0), first[f])

    return sorted(items, key=key)


def _missing_extras() -> set[str]:
    """The markers whose extra is not installed here (a base install has neither)."""
    import importlib.util

    need = {"blender": ("bpy", "pydantic", "yaml"), "torch": ("torch",)}
    return {m for m, mods in need.items() if any(importlib.util.find_spec(x) is None for x in mods)}


_MISSING = _missing_extras()


def pytest_ignore_collect(collection_path, config):
    """A test file that needs an extra this environment lacks is not even imported (its imports would fail);
    with ``-m "not blender and not torch"`` it would be deselected anyway."""
    from extras import markers_for_file

    p = Path(collection_path)
    if p.suffix == ".py" and p.name.startswith("test_") and markers_for_file(p) & _MISSING:
        return True
    return None


def pytest_collection_modifyitems(session, config, items):
    from extras import markers_for_file

    marks: dict[Path, set[str]] = {}
    for it in items:
        f = Path(str(it.fspath))
        if f not in marks:
            marks[f] = markers_for_file(f)
        for m in sorted(marks[f]):
            it.add_marker(m)
    if not os.environ.get("PYTEST_XDIST_WORKER") or not DURATIONS.is_file():
        return  # one process: the files in their usual order
    try:
        seconds = json.loads(DURATIONS.read_text())
    except ValueError:
        return
    items[:] = order_by_file_seconds(items, seconds)


@pytest.fixture(autouse=True)
def _signals_restored():
    """Every test leaves SIGINT, SIGTERM and the signal wake-up fd as it found them. A command run in-process
    (``main(argv)``) installs the CLI's handlers and, once a run starts, the interrupt watcher's wake-up pipe
    (generator/run/interrupts.py), which ends the process on the next SIGINT; a later test raising SIGINT at
    itself must not meet them."""
    import signal

    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, h in handlers.items():
        if h is not None:
            signal.signal(s, h)
    try:
        signal.set_wakeup_fd(-1)
    except ValueError:  # not the main thread
        pass


def shared_dataset(tmp_path_factory, name: str, config: Path) -> Path:
    """``config`` generated as a user runs it, once for the whole run: the first pytest-xdist worker to ask
    generates it under a file lock in the run's shared temporary folder, the others wait for it and read the
    same folder (one process alone generates it in its own). Tests that change files copy it first."""
    import fcntl

    from cli_runner import generate

    base = tmp_path_factory.getbasetemp()
    root = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    out, done = root / f"shared_{name}" / "ds", root / f"shared_{name}.done"
    with open(root / f"shared_{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, also if generate fails
        if not done.is_file():
            shutil.rmtree(out.parent, ignore_errors=True)  # what a failed attempt left
            generate(config, out)
            done.touch()
    return out


@pytest.fixture(scope="session")
def tiny_ds(tmp_path_factory) -> Path:
    """tests/data/tiny.yaml generated as a user runs it (1 scene x 2 views, no extra flags), once per run
    (:func:`shared_dataset`) for the files that only read it; a test that changes files copies it first."""
    return shared_dataset(tmp_path_factory, "tiny", Path(__file__).parent / "data" / "tiny.yaml")


@pytest.fixture(scope="session")
def labels_table_ds(tmp_path_factory) -> Path:
    """A table-top dataset (tests/data/labels_table.yaml: 2 scenes x 2 views, 192x144) with depth_exr/ and
    instance_id/, for the mask_seen, keypoint and export tests (rendered once per run)."""
    return shared_dataset(
        tmp_path_factory, "labels_table", Path(__file__).parent / "data" / "labels_table.yaml"
    )


@pytest.fixture(scope="session")
def labels_field_ds(tmp_path_factory) -> Path:
    """A field dataset (tests/data/labels_field.yaml: 1 scene x 3 views, 160x120, leaves on berries) with
    depth_exr/ and instance_id/, for the mask_seen, keypoint and export tests (rendered once per run)."""
    return shared_dataset(
        tmp_path_factory, "labels_field", Path(__file__).parent / "data" / "labels_field.yaml"
    )
