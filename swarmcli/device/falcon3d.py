"""The Falcon in a 3-D network (issue 33 item 4): its three axes steer the gradient's three.

``falcon.grip.GripMapping`` maps the grip's x and y to (gx, gy) within a disc; here
``GripMapping3D`` maps x, y and z: x right -> GX, y up -> GY, and z (the grip's depth axis,
towards the operator positive) -> GZ, the vertical gradient. The offsets from the workspace
centre are fractions of the half range, the same dead zone applied to the deflection's size
in the ball, and the gradient at most the limit (a deflection beyond the ball is scaled onto
it). The haptic loop keeps the 2-D mapping's spring (to the neutral position, in all three
axes as before). ``--haptics guide`` pulls in 3-D: the spring's neutral point moves to the
grip position that commands half the 3-D autopilot's gradient (``autopilot3d.RouteFollower``,
which follows the route's centre line and holds the chains' weight), the vertical part on
the grip's z, so following the pull steers along the route in space.

``FalconInput3D`` and ``MockFalconInput3D`` are the Falcon inputs (``--input falcon``,
``mock``) with that mapping.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from swarmcli.device.falcon.grip import GripMapping
from swarmcli.device.falcon.input import FalconInput, HapticSettings, MockFalconInput


@dataclass(frozen=True)
class GripMapping3D(GripMapping):
    """Grip position (m) -> gradient (T/m): x -> GX, y -> GY, z -> GZ."""

    def deflection_3d(self, position_m: Sequence[float]) -> tuple[float, float, float]:
        """(u, v, w): the grip's offsets as fractions of the half range, in the unit ball,
        dead zone applied; zero for a position that is not finite."""
        d = [(float(position_m[k]) - self.centre_m[k]) / self.half_range_m for k in range(3)]
        size = math.hypot(*d)
        if not math.isfinite(size) or size <= self.dead_zone:
            return (0.0, 0.0, 0.0)
        scaled = min(1.0, (size - self.dead_zone) / (1.0 - self.dead_zone))
        return (d[0] / size * scaled, d[1] / size * scaled, d[2] / size * scaled)

    def gradient(self, position_m: Sequence[float]) -> tuple[float, float, float]:  # type: ignore[override]
        """The commanded gradient (GX, GY, GZ) in T/m, at most the limit in magnitude."""
        u, v, w = self.deflection_3d(position_m)
        g = self.limit_T_per_m
        return (u * g, v * g, w * g)

    def position_of(self, deflection: Sequence[float], z_m: float | None = None
                    ) -> tuple[float, float, float]:
        """The grip position that commands a deflection (u, v, w) (inverse of
        ``deflection_3d``); (u, v) as in 2-D, at the centre's z unless ``z_m`` is given."""
        if len(deflection) < 3:
            return super().position_of(deflection, z_m)
        d = [float(c) for c in deflection[:3]]
        size = math.hypot(*d)
        if size > 1.0:
            d, size = [c / size for c in d], 1.0
        r = 0.0 if size == 0 else (self.dead_zone + size * (1.0 - self.dead_zone)) / size
        c = self.centre_m
        return (c[0] + d[0] * r * self.half_range_m, c[1] + d[1] * r * self.half_range_m,
                c[2] + d[2] * r * self.half_range_m)


class _Guide3D:
    """``observe`` for ``--haptics guide`` in a 3-D network: the 3-D autopilot's command for
    the running trial, as a deflection in the unit ball, to the haptic loop."""

    settings: HapticSettings
    loop: Any
    limit: float

    def observe(self, trial) -> None:
        if self.settings.mode != "guide" or self.loop is None:
            return
        from swarmcli.device.autopilot3d import RouteFollower

        if trial is not getattr(self, "_guided", None):
            self._pilot = RouteFollower("expert", self.limit)
            self._guided, self._guided_t = trial, -math.inf
        advancing = trial.time_s > self._guided_t  # the first look at a new trial counts
        self._guided_t = trial.time_s
        if trial.finished or not advancing:  # stopped or paused: only the spring
            self.loop.set_guide((0.0, 0.0, 0.0))
            return
        self._pilot.observe(trial)
        g = self._pilot.gradient_at(trial.time_s)
        limit = trial.params.gradient_limit_T_per_m
        self.loop.set_guide(tuple(c / limit for c in g) if limit > 0 else (0.0, 0.0, 0.0))


class FalconInput3D(_Guide3D, FalconInput):
    """``--input falcon`` in a 3-D network."""

    dims = 3

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(),
                 **options):
        super().__init__(limit_T_per_m, settings, **options)
        self.mapping = GripMapping3D(self.limit)


class MockFalconInput3D(_Guide3D, MockFalconInput):
    """``--input mock`` (the Falcon on the fake backend) in a 3-D network."""

    dims = 3

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(),
                 **options):
        super().__init__(limit_T_per_m, settings, **options)
        self.mapping = GripMapping3D(self.limit)
