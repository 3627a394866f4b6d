"""The version of swarm: one number for the package (pyproject.toml reads it), the CLI's
``swarm --version``, every log and field file, and the documentation site."""

__version__ = "0.2.0"
