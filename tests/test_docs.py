"""The docs cannot drift from the code: every shell block of README.md and docs/*.md is either run here or
marked as not runnable with a reason, every relative link resolves, and every flag the docs name exists.

A page marks a block it cannot run with an HTML comment on the line before the fence (blank lines between
are allowed), e.g. ``<!-- docs-check: skip (needs Slurm) -->``. Every other ```bash / ```sh / ```console
block runs, in page order (README.md first, then the pages in the order of mkdocs.yml's nav), in one scratch
folder, so a later block uses what an earlier one made (``out/demo``, one tiny dataset shared by the BOP
tools and the trainer). The commands run as written, with the venv's bin on PATH and this checkout first on
PYTHONPATH; only the configs are shrunk: the scratch folder's ``configs/`` holds copies of the repository's
configs with one scene, two views of 64x48 at 1 sample, one strawberry model (generator configs) or a 64x64 input, one epoch of
two steps (trainer configs). A config another page adds is shrunk the same way when its keys are these.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from cli_runner import ROOT

SHELL_LANGS = {"bash", "sh", "console", "shell"}
SKIP_RE = re.compile(r"<!--\s*docs-check:\s*skip\s*\((?P<reason>[^)]+)\)\s*-->")
FENCE_RE = re.compile(r"^(?P<indent> {0,3})(?P<fence>`{3,}|~{3,})\s*(?P<lang>[\w+-]*)")
# the subcommands that no test can run as written, and why; they must still appear in a skip block
NOT_RUNNABLE = {("strawberry-synth", "build-addon"): "downloads the add-on's wheels from PyPI"}
README_MAX_LINES = 250


@dataclass
class Block:
    page: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    skip: str | None  # the reason, for a block that is not run

    @property
    def where(self) -> str:
        page = self.page.relative_to(ROOT) if ROOT in self.page.parents else self.page.name
        return f"{page}:{self.line}"

    def commands(self) -> list[str]:
        """The command lines, continuation lines joined (console blocks: the lines after `$ `)."""
        lines = self.text.splitlines()
        if self.lang == "console":
            out, cont = [], False
            for ln in lines:
                if ln.startswith("$ ") or cont:
                    out.append(ln[2:] if ln.startswith("$ ") and not cont else ln)
                    cont = ln.endswith("\\")
            lines = out
        joined, cur = [], ""
        for ln in lines:
            if ln.endswith("\\"):
                cur += (ln[:-1].lstrip() if cur else ln[:-1]).rstrip() + " "
                continue
            joined.append(cur + ln.lstrip() if cur else ln)
            cur = ""
        if cur:
            joined.append(cur)
        return [c for c in joined if c.strip() and not c.lstrip().startswith("#")]

    def script(self) -> str:
        return "\n".join(self.commands()) if self.lang == "console" else self.text


def nav_pages() -> list[Path]:
    """README.md, then the pages in mkdocs.yml's nav order (those present), then any other docs/*.md."""
    cfg = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    order: list[str] = []

    def walk(item):
        if isinstance(item, str):
            order.append(item)
        elif isinstance(item, dict):
            for v in item.values():
                walk(v)
        elif isinstance(item, list):
            for v in item:
                walk(v)

    walk(cfg["nav"])
    docs = ROOT / "docs"
    pages = [docs / p for p in order if (docs / p).is_file()]
    pages += sorted(p for p in docs.glob("*.md") if p not in pages)
    return [ROOT / "README.md", *pages]


def blocks_of(page: Path) -> list[Block]:
    out: list[Block] = []
    lines = page.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE_RE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start = m["fence"], m["lang"].lower(), i
        j = i + 1
        while j < len(lines) and not lines[j].strip().startswith(fence):
            j += 1
        if lang in SHELL_LANGS:
            k = start - 1
            while k >= 0 and not lines[k].strip():
                k -= 1
            sm = SKIP_RE.search(lines[k]) if k >= 0 else None
            body = "\n".join(ln[len(m["indent"]) :] for ln in lines[start + 1 : j])
            out.append(Block(page, start + 1, "sh" if lang == "shell" else lang, body, sm and sm["reason"]))
        i = j + 1
    return out


PAGES = nav_pages()
BLOCKS = [b for p in PAGES for b in blocks_of(p)]
RUN = [b for b in BLOCKS if b.skip is None]


def cli_parsers() -> dict[str, dict[str, set[str]]]:
    """Per CLI, per subcommand ("" for the top level), the option strings its parser accepts."""
    from generator.cli import build_parser as synth_parser
    from trainer.cli import build_parser as pose_parser

    out: dict[str, dict[str, set[str]]] = {}
    for name, build in (("strawberry-synth", synth_parser), ("strawberry-pose", pose_parser)):
        ap = build()
        subs = next(a for a in ap._actions if a.__class__.__name__ == "_SubParsersAction")
        out[name] = {"": set(ap._option_string_actions)}
        for cmd, sp in subs.choices.items():
            opts = set(sp._option_string_actions)
            for group in (a for a in sp._actions if a.__class__.__name__ == "_SubParsersAction"):
                for nested in group.choices.values():  # `export yolo`: a group's flags are its members'
                    opts |= set(nested._option_string_actions)
            out[name][cmd] = opts
    return out


_ALIASES = {("python", "-m", "generator"): "strawberry-synth", ("python", "-m", "trainer"): "strawberry-pose"}
FLAG_RE = re.compile(r"(?<![\w-])--[A-Za-z][\w-]*")


def cli_calls(command: str) -> list[tuple[str, str, list[str]]]:
    """(cli, subcommand, flags) of each project CLI call in one shell command line."""
    try:
        toks = shlex.split(command, comments=True)
    except ValueError:
        toks = command.split()
    calls, i = [], 0
    while i < len(toks):
        cli = None
        py = ("python", *toks[i + 1 : i + 3])
        if toks[i] in ("strawberry-synth", "strawberry-pose"):
            cli, i = toks[i], i + 1
        elif Path(toks[i]).name in ("python", "python3") and py in _ALIASES:
            cli, i = _ALIASES[py], i + 3
        elif toks[i] == "generate.py" and toks[i + 1 : i + 2] == ["--"]:
            # `blender -b -P generate.py -- ARGS`: the arguments of `generate`
            cli, i = "strawberry-synth", i + 2
            toks.insert(i, "generate")
        if cli is None:
            i += 1
            continue
        end = next((k for k in range(i, len(toks)) if toks[k] in ("&&", "||", ";", "|")), len(toks))
        args = toks[i:end]
        sub = args[0] if args and not args[0].startswith("-") else ""
        flags = [t.split("=", 1)[0] for t in args if FLAG_RE.fullmatch(t.split("=", 1)[0])]
        calls.append((cli, sub, flags))
        i = end
    return calls


# ---------------------------------------------------------------------------------------------- fast checks


def test_pages_have_shell_blocks_and_skips_give_reasons():
    assert len(PAGES) >= 2 and RUN, "no page or no runnable block found"
    for b in BLOCKS:
        assert b.skip is None or b.skip.strip(), f"{b.where}: a skip marker needs a reason"
        assert b.commands(), f"{b.where}: a shell block without a command"
    skipped = [b for b in BLOCKS if b.skip]
    print(f"{len(BLOCKS)} shell blocks: {len(RUN)} run, {len(skipped)} skipped")
    for b in skipped:
        print(f"  skip {b.where}: {b.skip}")


def test_skip_marker_is_only_recognised_right_before_a_fence(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "<!-- docs-check: skip (needs Slurm) -->\n\n```bash\nsbatch x\n```\n\n"
        "<!-- docs-check: skip (needs Slurm) -->\ntext between\n```console\n$ echo a \\\n  b\nout\n```\n"
    )
    a, b = blocks_of(page)
    assert a.skip == "needs Slurm" and a.commands() == ["sbatch x"]
    assert b.skip is None and b.commands() == ["echo a b"]


def test_readme_is_short():
    n = len((ROOT / "README.md").read_text(encoding="utf-8").splitlines())
    assert n <= README_MAX_LINES, f"README.md has {n} lines (at most {README_MAX_LINES})"


def test_every_subcommand_is_run_by_a_block():
    parsers = cli_parsers()
    run = {(c, s) for b in RUN for cmd in b.commands() for c, s, _ in cli_calls(cmd)}
    shown = {(c, s) for b in BLOCKS for cmd in b.commands() for c, s, _ in cli_calls(cmd)}
    missing = []
    for cli, subs in parsers.items():
        for sub in subs:
            if not sub:
                continue
            if (cli, sub) in NOT_RUNNABLE:
                assert (cli, sub) in shown, f"`{cli} {sub}` ({NOT_RUNNABLE[cli, sub]}) is in no shell block"
            elif (cli, sub) not in run:
                missing.append(f"{cli} {sub}")
    assert not missing, f"subcommands that no run block of the docs runs: {missing}"


def test_subcommand_check_catches_a_missing_one():
    # negative control: the matcher sees calls through both spellings, and nothing in a comment
    assert cli_calls("strawberry-synth validate out/demo --workers 2  # --nope") == [
        ("strawberry-synth", "validate", ["--workers"])
    ]
    assert cli_calls("python -m trainer evaluate --dataset d && strawberry-synth stats d --out s") == [
        ("strawberry-pose", "evaluate", ["--dataset"]),
        ("strawberry-synth", "stats", ["--out"]),
    ]


LINK_RE = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
CODE_SPAN_RE = re.compile(r"`([^`\n]+)`")


def _prose(page: Path) -> str:
    """The page without its fenced blocks (their text is checked as commands)."""
    out, fence = [], None
    for ln in page.read_text(encoding="utf-8").splitlines():
        m = FENCE_RE.match(ln)
        if fence is None and m:
            fence = m["fence"]
        elif fence is not None and ln.strip().startswith(fence):
            fence = None
        elif fence is None:
            out.append(ln)
    return "\n".join(out)


def broken_links(page: Path) -> list[str]:
    bad = []
    for m in LINK_RE.finditer(CODE_SPAN_RE.sub("", _prose(page))):
        target = m["target"]
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue
        path = (page.parent / target.split("#", 1)[0]).resolve()
        if not path.exists():
            bad.append(f"{page.name}: {target}")
        elif page.parent.name == "docs" and ROOT / "docs" not in path.parents:
            bad.append(
                f"{page.name}: {target} leaves docs/ (MkDocs cannot publish it; name the file as code)"
            )
    return bad


def test_relative_links_resolve():
    bad = [x for p in PAGES for x in broken_links(p)]
    assert not bad, f"broken links: {bad}"


def test_link_check_catches_a_broken_link(tmp_path):
    page = tmp_path / "p.md"
    (tmp_path / "there.md").write_text("x")
    page.write_text(
        "[a](there.md) [b](gone.md#x) [c](https://x.org/y) `[d](in_code.md)` ![e](img/none.png)\n"
    )
    assert broken_links(page) == ["p.md: gone.md#x", "p.md: img/none.png"]


def unknown_flags(page: Path, parsers: dict[str, dict[str, set[str]]]) -> list[str]:
    """Flags named in the page that the parser they belong to does not accept."""
    every = set().union(*(opts for subs in parsers.values() for opts in subs.values()))
    bad = []

    def check_call(cli, sub, flags, where):
        opts = parsers[cli].get(sub)
        if opts is None:
            bad.append(f"{where}: `{cli} {sub}`: no such subcommand")
            return
        bad.extend(f"{where}: `{cli} {sub}` has no {f}" for f in flags if f not in opts | parsers[cli][""])

    for b in blocks_of(page):
        for cmd in b.commands():
            for cli, sub, flags in cli_calls(cmd):
                check_call(cli, sub, flags, b.where)
    subs_of = {s: cli for cli in ("strawberry-pose", "strawberry-synth") for s in parsers[cli] if s}
    for span in CODE_SPAN_RE.findall(_prose(page)):
        calls = cli_calls(span)
        first = span.split()[0] if span.split() else ""
        if calls:
            for cli, sub, flags in calls:
                check_call(cli, sub, flags, page.name)
        elif first in subs_of and FLAG_RE.search(span):
            # `generate --out DIR [--scenes N]`: a subcommand's usage (strawberry-synth's if both have it)
            check_call(subs_of[first], first, FLAG_RE.findall(span), page.name)
        elif first.startswith("--"):
            # a flag on its own (`--max-pixels`, `--set KEY=VALUE`): some command of the project has it
            bad.extend(
                f"{page.name}: no command has {f}" for f in FLAG_RE.findall(span)[:1] if f not in every
            )
    return bad


def test_every_flag_named_exists():
    parsers = cli_parsers()
    bad = [x for p in PAGES for x in unknown_flags(p, parsers)]
    assert not bad, "flags the docs name that the CLIs do not have:\n" + "\n".join(bad)


def test_flag_check_catches_a_wrong_flag(tmp_path):
    page = tmp_path / "p.md"
    page.write_text(
        "Use `--max-pixels` or `--no-such-flag`, `validate DATASET [--workers N] [--wrokers N]`.\n\n"
        "```bash\nstrawberry-pose train --dataset d --out r --lr 3\nstrawberry-synth nosuch --x\n```\n"
    )
    bad = unknown_flags(page, cli_parsers())
    assert bad == [
        "p.md:3: `strawberry-pose train` has no --lr",
        "p.md:3: `strawberry-synth nosuch`: no such subcommand",
        "p.md: no command has --no-such-flag",
        "p.md: `strawberry-synth validate` has no --wrokers",
    ]


# ---------------------------------------------------------------------------------------------- the run


def shrink(cfg: dict) -> dict:
    """A config of the same kind made tiny, for the keys it has (generator or trainer schema)."""
    if isinstance(cfg.get("dataset"), dict) or isinstance(cfg.get("camera"), dict):
        ds = cfg.setdefault("dataset", {})
        ds.update(scenes=1, views_per_scene=2)
        cam = cfg.setdefault("camera", {})
        f = 64 / cam.get("width", 640)
        for k in ("fx", "fy", "cx", "cy"):
            if k in cam:
                cam[k] = round(cam[k] * f, 4)
        cam.update(width=64, height=48)
        cfg.setdefault("render", {}).update(samples=1, denoise=False)
        # one strawberry model (building and measuring the six takes most of a tiny run), few objects
        cfg.setdefault("strawberries", {}).update(variants=1, count=[2, 3])
        cfg.setdefault("distractors", {}).update(count=[0, 1])
        if isinstance(cfg.get("field"), dict):
            cfg["field"]["plants_per_row"] = [2, 2]
    if "model" in cfg or "input_size" in cfg or "epochs" in cfg:
        cfg.update(input_size=[64, 64], epochs=1, batch_size=2, max_steps=2, num_workers=0, warmup_epochs=0)
    return cfg


@pytest.fixture(scope="module")
def scratch(tmp_path_factory) -> Path:
    """A scratch folder with tiny copies of the repository's configs; the blocks run in it, in order."""
    d = tmp_path_factory.mktemp("docs_run")
    (d / "configs").mkdir()
    for src in sorted((ROOT / "configs").glob("*.yaml")):
        cfg = yaml.safe_load(src.read_text(encoding="utf-8")) or {}
        (d / "configs" / src.name).write_text(yaml.safe_dump(shrink(cfg), sort_keys=False))
    return d


def block_env(scratch: Path) -> dict[str, str]:
    bin_dir = str(Path(sys.executable).parent)
    env = dict(os.environ)
    env.update(
        PATH=bin_dir + os.pathsep + env.get("PATH", ""),
        PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""),
        MPLBACKEND="Agg",
        OMP_NUM_THREADS="1",
        PYTHONDONTWRITEBYTECODE="1",
    )
    return env


def test_shrink_keeps_the_kind_and_scales_intrinsics():
    paper = shrink(
        {"dataset": {"scenes": 40}, "camera": {"width": 640, "height": 480, "fx": 572.4, "cx": 320}}
    )
    assert paper["dataset"] == {"scenes": 1, "views_per_scene": 2} and paper["strawberries"]["variants"] == 1
    assert paper["camera"] == {"width": 64, "height": 48, "fx": 57.24, "cx": 32.0}
    trainer = shrink({"model": "nano", "epochs": 30, "input_size": [320, 256]})
    assert trainer["epochs"] == 1 and trainer["input_size"] == [64, 64] and "dataset" not in trainer


_T0: list[float] = []


@pytest.mark.slow
@pytest.mark.recipe
@pytest.mark.parametrize("block", RUN, ids=[b.where for b in RUN])
def test_block_runs(block: Block, scratch: Path):
    """The block's commands, as written, in the shared scratch folder (blocks depend on earlier ones)."""
    if not _T0:
        _T0.append(time.monotonic())
    bash = shutil.which("bash") or "/bin/bash"
    script = "set -euo pipefail\n" + block.script()
    r = subprocess.run(
        [bash, "-c", script],
        cwd=scratch,
        env=block_env(scratch),
        capture_output=True,
        text=True,
        timeout=300,
        stdin=subprocess.DEVNULL,
    )
    tail = (r.stdout[-2000:] + "\n" + r.stderr[-3000:]).strip()
    assert r.returncode == 0, (
        f"{block.where} exited {r.returncode}:\n{block.script()}\n--- output ---\n{tail}"
    )
    print(f"{block.where}: ok, {time.monotonic() - _T0[0]:.1f} s since the first block")


# ---------------------------------------------------------------------------------------------- tables

TABLE_ROW_RE = re.compile(r"^\|\s*(?P<first>[^|]*?)\s*\|\s*(?P<rest>.*)\|\s*$")


def table_rows(page: Path) -> list[tuple[str, str]]:
    out = []
    for ln in _prose(page).splitlines():
        m = TABLE_ROW_RE.match(ln)
        if m:
            out.append((m["first"], m["rest"]))
    return out


def schema_key_drift(page: Path) -> list[str]:
    """The config table of the generating page against the schema (generator/spec/config.py), both ways."""
    from generator.spec.config import Config

    sections = {
        name: f.annotation
        for name, f in Config.model_fields.items()
        if isinstance(f.annotation, type) and hasattr(f.annotation, "model_fields")
    }
    bad, seen = [], set()
    for first, rest in table_rows(page):
        m = re.fullmatch(r"`(\w+)`", first)
        name = m[1] if m else "" if first == "(top)" else None
        if name is None or (name and name not in sections and name not in Config.model_fields):
            continue
        seen.add(name)
        keys = re.findall(r"`(\w+)`", rest.split("|")[0])
        fields = sections[name].model_fields if name in sections else {}
        if not name:
            fields = {k: v for k, v in Config.model_fields.items() if k not in sections and k != "field"}
        if name == "field":  # documented on the field scenes page
            continue
        bad += [f"`{name}` has no key `{k}`" for k in keys if k not in fields]
        bad += [f"`{name}`: key `{k}` is not in the table" for k in fields if k not in keys]
    bad += [f"section `{s}` is not in the table" for s in sections if s not in seen]
    return bad


def test_config_table_matches_the_schema():
    bad = schema_key_drift(ROOT / "docs" / "generating.md")
    assert not bad, "docs/generating.md's config table and generator/spec/config.py differ:\n" + "\n".join(
        bad
    )


def test_config_table_check_catches_a_missing_key(tmp_path):
    page = tmp_path / "p.md"
    text = (ROOT / "docs" / "generating.md").read_text(encoding="utf-8")
    page.write_text(text.replace("`jpg_quality`, ", "`jpeg_quality`, ", 1))
    assert schema_key_drift(page) == [
        "`dataset` has no key `jpeg_quality`",
        "`dataset`: key `jpg_quality` is not in the table",
    ]


def test_check_table_matches_the_validator():
    from bop.validate.checks import CHECKS

    named = [
        m[1] for first, _ in table_rows(ROOT / "docs" / "bop.md") if (m := re.fullmatch(r"`([\w.]+)`", first))
    ]
    named = [n for n in named if "." in n]
    assert sorted(named) == sorted(CHECKS), "docs/bop.md's check table and bop/validate/'s CHECKS differ"
