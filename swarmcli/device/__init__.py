"""Inputs: what an input is (``inputs``), which one a session uses (``chooser``), and the inputs.

``scripted`` (none, constant, script), ``autopilot`` (the controllers of ``core.control`` as an
input), ``keyboard`` (steering keys in cbreak mode), ``replay_keys`` (the player's keys) and
``falcon/`` (the Novint Falcon over USB, and a fake one for tests and ``--input mock``).
"""
