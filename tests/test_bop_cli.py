"""One CLI per product: `strawberry-bop` (bop.cli) is the BOP tools' command line, and `strawberry-synth`
offers the same commands through it (one definition of their flags), with its own name in messages."""

import json
import subprocess
import sys

from cli_runner import (
    ROOT,  # noqa: E402  (the checkout: tests/cli_runner.py)
    run_main,
)

FIXTURE = ROOT / "tests" / "fixtures" / "blenderproc_primitives"
# the BOP tools' commands a user can run (docs/bop.md)
COMMANDS = ("validate", "validate-files", "visualize", "stats", "report", "export-coco", "export")


def _subcommands(parser) -> set[str]:
    return set(next(a for a in parser._actions if a.dest == "cmd").choices)


def test_the_generator_cli_offers_the_bop_tools_from_bop_cli():
    from bop.cli import build_parser as bop_parser
    from generator.cli import build_parser as synth_parser

    assert _subcommands(bop_parser()) == set(COMMANDS)
    generator_own = {"generate", "export-models", "preview-assets", "merge", "build-addon"}
    assert _subcommands(synth_parser()) == set(COMMANDS) | generator_own
    # the same flags: one definition (bop.cli.add_commands)
    for cmd in COMMANDS:
        a = next(x for x in bop_parser()._actions if x.dest == "cmd").choices[cmd]
        b = next(x for x in synth_parser()._actions if x.dest == "cmd").choices[cmd]
        assert [o.option_strings for o in a._actions] == [o.option_strings for o in b._actions], cmd


def test_validate_by_either_cli_is_the_same_run(tmp_path):
    reports = {}
    for module in ("bop", "generator"):
        rep = tmp_path / f"{module}.json"
        r = run_main(module, ["validate", FIXTURE, "--max-images", "1", "--report", rep])
        assert r.returncode == 0, r.stderr
        d = json.loads(rep.read_text())
        d.pop("seconds")
        reports[module] = d
    assert reports["bop"] == reports["generator"] and reports["bop"]["passed"]


def test_errors_name_the_command_line_that_was_run(tmp_path):
    missing = tmp_path / "nothing"
    for module, prog in (("bop", "strawberry-bop"), ("generator", "strawberry-synth")):
        r = run_main(module, ["stats", missing, "--out", tmp_path / "s"])
        assert r.returncode == 2 and r.stderr.startswith(f"{prog} stats: error: DATASET {missing}"), r.stderr
        assert "Traceback" not in r.stderr


def test_python_m_bop_cli_runs_without_the_generator():
    """The BOP tools' command line imports nothing of the generator (nor bpy, pydantic, yaml)."""
    code = (
        "import sys; from bop.cli import main; rc = main(['validate', sys.argv[1], '--max-images', '1']); "
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('generator', 'bpy', 'pydantic', 'yaml')); "
        "print('LEAKED', bad); sys.exit(rc)"
    )
    r = subprocess.run([sys.executable, "-c", code, str(FIXTURE)], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "LEAKED []" in r.stdout, r.stdout[-2000:]
