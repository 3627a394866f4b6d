"""``python -m swarmcli``: the same as the ``swarm`` command."""

from swarmcli.cli import main

main()
