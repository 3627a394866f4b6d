"""The command reference of the documentation site, generated from the Typer app itself
(typer's own Markdown generator, as ``typer ... utils docs`` runs it), so that it cannot fall
behind the code: ``docs/hooks.py`` puts it into ``docs/reference/commands.md`` at build time.
Nothing else imports this module."""

from __future__ import annotations

import re

import typer
import typer.main
from typer.cli import get_docs_for_click

from swarmcli.cli.app import app


def markdown() -> str:
    """Every command of ``swarm``, its usage, arguments, options and subcommands, as Markdown
    whose headings start at level 2 (``## swarm steer``)."""
    command = typer.main.get_command(app)
    ctx = typer.Context(command, info_name="swarm")
    text = get_docs_for_click(obj=command, ctx=ctx, name="swarm", indent=1)
    text = text.split("\n", 1)[1]  # the page has its own title
    return _brackets_as_text(text)


def _brackets_as_text(text: str) -> str:
    """Brackets in help texts ("[default: 5]", "EXP.h5[@T] [default T: ...]") escaped, so
    that Markdown does not read them as references; code spans and fences left as they
    are."""
    parts = re.split(r"(```.*?```|`[^`\n]*`)", text, flags=re.S)
    return "".join(part if part.startswith("`") else part.replace("[", "\\[")
                   for part in parts)
