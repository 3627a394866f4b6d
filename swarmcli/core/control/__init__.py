"""The autopilots that play the operator (``autopilots``), the maps they steer by
(``maps``: geodesic distance to the goal, the route's vessels) and the expert's compiled
per-chain pass (``expert_pass``).

May import ``grid``, ``network`` and ``kernels`` (status codes, lookups); never the engine:
an autopilot sees positions and statuses, and the session hands its command to the engine.
"""
