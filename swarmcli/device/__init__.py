"""Inputs: what an input is (``inputs``), which one a session uses (``chooser``), and the inputs.

``scripted`` (none, constant, script), ``autopilot`` (the controllers of ``core.control`` as an
input), ``operator`` (the simulated person), ``keyboard`` (steering keys), ``replay_keys`` (the
player's keys), ``key_source`` (keys from a POSIX terminal or a Windows console) and
``falcon/`` (the Novint Falcon over USB, and a fake one for tests and ``--input mock``).
May import core, signals, fileio and errors; nothing that presents, records or runs sessions.
"""
