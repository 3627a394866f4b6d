"""``python -m swarmcli``: the same as the ``swarm`` command."""

from swarmcli.cli.app import main

main()
