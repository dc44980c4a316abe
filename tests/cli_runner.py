"""Run a CLI's ``main(argv)`` in this process as a user's shell would see it, for the many refusal cases.

A subprocess costs an interpreter start and the project's imports (1-5 s); a refusal needs neither. The
result is a ``subprocess.CompletedProcess``, so a case can move between the two routes unchanged: the exit
code (``SystemExit`` included: argparse errors), what was printed to stdout and stderr, and an uncaught
exception as the traceback Python would print, which the cases assert is absent. Signal handlers, the
environment and the working directory are restored afterwards. The suite keeps true subprocess cases for
each family where exit codes of a real process, signals or interpreter start-up are what is tested.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import signal
import subprocess
import sys
import traceback
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def checkout_env() -> dict[str, str]:
    """The environment for a subprocess that runs this checkout: it first on PYTHONPATH, no MAKEFLAGS (a
    ``make`` the test starts must not join the make that may run pytest)."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("MAKEFLAGS", None)
    return env


def generate_command(config, out, *extra) -> list[str]:
    """``python -m generator generate --config CONFIG --out OUT --quiet EXTRA...`` as an argv list."""
    return [
        sys.executable,
        "-m",
        "generator",
        "generate",
        "--config",
        str(config),
        "--out",
        str(out),
        "--quiet",
        *map(str, extra),
    ]


def generate_run(config, out, *extra, env: Mapping[str, str] | None = None) -> subprocess.CompletedProcess:
    """:func:`generate_command` of this checkout run to its end in a subprocess (a fresh bpy), its output
    captured as text, whatever its exit code. ``env``: variables added to :func:`checkout_env`'s."""
    return subprocess.run(
        generate_command(config, out, *extra),
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**checkout_env(), **(env or {})},
        stdin=subprocess.DEVNULL,
    )


def generate_start(config, out, *extra, env: Mapping[str, str] | None = None, **popen) -> subprocess.Popen:
    """:func:`generate_command` started in a subprocess and left running (for a test that interrupts it).
    ``env``: variables added to :func:`checkout_env`'s; ``popen``: ``subprocess.Popen`` arguments over the
    defaults (stdout and stderr discarded)."""
    return subprocess.Popen(
        generate_command(config, out, *extra),
        cwd=ROOT,
        env={**checkout_env(), **(env or {})},
        **{"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, **popen},
    )


def generate(config, out, *extra, env: Mapping[str, str] | None = None) -> Path:
    """:func:`generate_run`, asserting it succeeded (its output's tail in the message); returns ``out``."""
    r = generate_run(config, out, *extra, env=env)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return Path(out)


def _generator_main(argv):
    from generator.cli import main

    return main(argv)


def _trainer_main(argv):
    from trainer.cli import main

    return main(argv)


def _bop_main(argv):
    from bop.cli import main

    return main(argv)


MAINS: dict[str, Callable] = {"generator": _generator_main, "trainer": _trainer_main, "bop": _bop_main}


@contextlib.contextmanager
def _environment(env: Mapping[str, str] | None):
    if env is None:
        yield
        return
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def run_main(
    module: str, args: Iterable, env: Mapping[str, str] | None = None, cwd: Path = ROOT
) -> subprocess.CompletedProcess:
    """``python -m <module> *args`` (module "generator", "trainer" or "bop", i.e. bop.cli), in this process."""
    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    wakeup = signal.set_wakeup_fd(-1)  # the interrupt watcher's pipe, once a generate run has started
    signal.set_wakeup_fd(wakeup)
    old_cwd = os.getcwd()
    rc: int
    try:
        os.chdir(cwd)
        with _environment(env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = int(MAINS[module](argv) or 0)
            except SystemExit as e:
                code = e.code
                rc = code if isinstance(code, int) else (0 if code is None else 1)
                if code is not None and not isinstance(code, int):
                    print(code, file=err)
            except Exception:
                traceback.print_exc(file=err)
                rc = 1
    finally:
        os.chdir(old_cwd)
        for s, h in handlers.items():
            signal.signal(s, h)
        signal.set_wakeup_fd(wakeup)
    return subprocess.CompletedProcess([module, *argv], rc, out.getvalue(), err.getvalue())


def file_hashes(folder: Path) -> dict[str, str]:
    """{path relative to ``folder``: sha256 hex} of every file below ``folder`` (sorted; empty if none)."""
    folder = Path(folder)
    return {
        str(f.relative_to(folder)): hashlib.sha256(f.read_bytes()).hexdigest()
        for f in sorted(folder.rglob("*"))
        if f.is_file()
    }


def call_main(main: Callable, argv: Iterable, capsys) -> tuple[int, str]:
    """``main(argv)`` in this process under pytest's ``capsys``: (its exit code, argparse's ``SystemExit``
    included, and what it printed to stdout and stderr together)."""
    try:
        rc = main([str(a) for a in argv])
    except SystemExit as e:  # argparse
        rc = e.code
    cap = capsys.readouterr()
    return rc, cap.out + cap.err


def validate_in_a_terminal(root: Path, report: Path) -> subprocess.Popen:
    """``python -m generator validate ROOT --workers 2 --report REPORT`` of this checkout started in its own
    session (a signal to its process group is a terminal's Ctrl-C), SIGINT at its default as in a terminal's
    foreground job, stdout and stderr piped as text. A pytest started as a shell's background job (`make test
    &`, many CI runners) inherits SIGINT *ignored*, and an ignored SIGINT stays ignored in its children:
    validate would then rightly ignore the Ctrl-C and run to the end (exit 0)."""
    old = signal.getsignal(signal.SIGINT)
    if old is not None:  # a signal handled here is back at its default in the child (exec resets it)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return subprocess.Popen(
            [
                sys.executable,
                "-m",
                "generator",
                "validate",
                str(root),
                "--workers",
                "2",
                "--report",
                str(report),
            ],
            cwd=ROOT,
            env=checkout_env(),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)
