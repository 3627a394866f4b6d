"""Human studies (``swarm study``): protocols, counterbalancing, the runner, questionnaires,
each participant's table, status and export.

This room sits between the command line and the report and sweep layers: it may import
session, replay, device, view and core (and the leaves errors, fileio, signals), never cli.
Nothing here imports rich or typer: the terminal screens are plain text and escape codes.
"""
