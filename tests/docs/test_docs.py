"""The documentation is checked like code: every ``swarm`` command line shown in the README
and the site names commands and options that exist; the site builds in strict mode, and a
broken link fails that build; the README stays a front door and its test command is the one
CI runs. (The Python code blocks run as tests of their own: pytest-markdown-docs.)"""

from __future__ import annotations

import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import typer.main

from swarmcli.cli.app import app

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
PAGES = [p for p in PAGES if "generated" not in p.parts and "incoming" not in p.parts]
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)
SHELL = {"bash", "console", "sh", "shell"}
ENDS = {"|", "||", "&&", ";", ">", ">>", "2>", "2>&1", "&", "<"}


def command_lines(text: str) -> list[str]:
    """The ``swarm ...`` lines of the shell fences in ``text`` (continuations joined)."""
    out = []
    for lang, body in FENCE.findall(text):
        if lang not in SHELL:
            continue
        body = re.sub(r"\s*\\\n\s*", " ", body)
        for line in body.splitlines():
            line = line.strip()
            if lang == "console":  # a session: commands after the prompt, then output
                if not line.startswith("$ "):
                    continue
                line = line[2:]
            if line.startswith("swarm ") or line == "swarm":
                out.append(line)
    return out


def problems_of(line: str, root: Any) -> list[str]:
    """What in one command line does not exist: a subcommand or an --option."""
    try:
        tokens = shlex.split(line, comments=True)
    except ValueError as e:
        return [f"{line!r}: not a shell line ({e})"]
    for i, t in enumerate(tokens):
        if t in ENDS or t.startswith((">", "2>")):
            tokens = tokens[:i]
            break
    cmd = root  # typer's click command tree (typer vendors its own click)
    path = ["swarm"]
    found: list[str] = []
    for t in tokens[1:]:
        if hasattr(cmd, "commands") and not t.startswith("-"):
            sub = cmd.commands.get(t)
            if sub is None:
                found.append(f"{line!r}: {' '.join(path)} has no command {t!r}")
                break
            cmd, path = sub, [*path, t]
            continue
        if t.startswith("-") and t != "-" and not re.fullmatch(r"-\d.*", t):
            name = t.split("=", 1)[0]
            opts = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts)} | {"--help"}
            if name not in opts:
                found.append(f"{line!r}: {' '.join(path)} has no option {name}")
    return found


def test_every_command_line_in_the_docs_exists():
    root = typer.main.get_command(app)
    lines = {p: command_lines(p.read_text(encoding="utf-8")) for p in PAGES}
    assert sum(map(len, lines.values())) > 150  # the pages were read
    found = [f"{p.relative_to(ROOT)}: {msg}" for p, ls in lines.items() for line in ls
             for msg in problems_of(line, root)]
    assert found == []


def test_the_checker_finds_a_made_up_command_and_option():
    root = typer.main.get_command(app)
    assert problems_of("swarm steer --headless --json", root) == []
    assert problems_of("swarm flow solve --network tree5 -o f.npz | head", root) == []
    assert problems_of("swarm fly", root) == ["'swarm fly': swarm has no command 'fly'"]
    assert problems_of("swarm steer --speed 5", root) == [
        "'swarm steer --speed 5': swarm steer has no option --speed"]
    assert problems_of("swarm rig fields x", root)[0].endswith("has no command 'fields'")
    text = ("```bash\nswarm steer \\\n  --bogus\n```\n```python\nswarm = 1\n```\n"
            "```console\n$ swarm info a.h5\nswarm info: 3 frames\n```\n")
    assert command_lines(text) == ["swarm steer --bogus", "swarm info a.h5"]


def test_the_readme_is_a_front_door_whose_links_hold():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(readme.splitlines()) < 300
    links = re.findall(r"\]\((?!https?:|#|mailto:)([^)#\s]+)", readme)
    assert any(link.startswith("docs/") for link in links)
    missing = [link for link in links if not (ROOT / link).exists()]
    assert missing == []


def test_the_readme_test_command_is_what_ci_runs():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").strip().splitlines()[-1]
    assert ci.startswith("pip install -e") and "pytest" in ci and "mkdocs build --strict" in ci
    assert ci in [line.strip() for line in readme.splitlines()]


def _site_copy(tmp_path: Path) -> Path:
    """The docs and their config in a copy, without the gallery (its scripts run in the real
    build; here only pages and links matter)."""
    copy = tmp_path / "site-src"
    shutil.copytree(ROOT / "docs", copy / "docs",
                    ignore=shutil.ignore_patterns("generated", "incoming"))
    shutil.copytree(ROOT / "schemas", copy / "schemas")
    shutil.copytree(ROOT / "swarmcli", copy / "swarmcli",
                    ignore=shutil.ignore_patterns("__pycache__"))
    config = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    config = re.sub(r"  - gallery:\n(      .*\n)+", "", config)
    config = config.replace("  - Gallery: generated/gallery\n", "")
    (copy / "mkdocs.yml").write_text(config, encoding="utf-8")
    (copy / "docs" / "generated" / "gallery").mkdir(parents=True)
    (copy / "docs" / "generated" / "gallery" / "index.md").write_text("# Gallery\n")
    return copy


def _build(where: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "-d",
                           str(where / "site")], cwd=where, capture_output=True, text=True,
                          env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
                          timeout=600)


@pytest.mark.slow
def test_a_broken_link_fails_the_strict_build(tmp_path):
    copy = _site_copy(tmp_path)
    ok = _build(copy)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    assert (copy / "site" / "reference" / "commands" / "index.html").exists()
    html = (copy / "site" / "reference" / "commands" / "index.html").read_text()
    assert "--gradient-limit" in html and "\\[" not in html  # generated from the app
    root = typer.main.get_command(app)
    every = [f"swarm-{name}" for name in root.commands]
    every += [f"swarm-{name}-{sub}" for name, c in root.commands.items()
              for sub in getattr(c, "commands", {})]
    assert len(every) > 40
    assert [a for a in every if f'id="{a}"' not in html] == []
    page = copy / "docs" / "getting-started.md"
    page.write_text(page.read_text() + "\nSee [the missing page](no-such-page.md).\n")
    broken = _build(copy)
    assert broken.returncode != 0
    assert "no-such-page.md" in broken.stdout + broken.stderr
