"""The ``swarm`` app as a click command, for the documentation's command reference
(mkdocs-click reads ``command``); nothing else imports this module."""

from __future__ import annotations

import typer.main

from swarmcli.cli.app import app

command = typer.main.get_command(app)
