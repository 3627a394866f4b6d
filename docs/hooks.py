"""mkdocs hooks: the site carries the package's version (the one number of
``swarmcli/_version.py``, which the wheel, ``swarm --version`` and this site share), and the
command reference page gets the commands generated from the Typer app
(``swarmcli.cli.reference``) where it says ``<!-- commands -->``."""

from __future__ import annotations

from swarmcli._version import __version__


def on_config(config, **kwargs):
    config["site_name"] = f"swarm {__version__}"
    return config


def on_page_markdown(markdown, page, config, files, **kwargs):
    if "<!-- commands -->" in markdown:
        from swarmcli.cli.reference import markdown as commands

        markdown = markdown.replace("<!-- commands -->", commands())
    return markdown
