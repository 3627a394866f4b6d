"""The Falcon in a 3-D network (issue 33 item 4): its three axes steer the gradient's three.

``falcon.grip.GripMapping`` maps the grip's x and y to (gx, gy) within a disc; here
``GripMapping3D`` maps x, y and z: x right -> GX, y up -> GY, and z (the grip's depth axis,
towards the operator positive) -> GZ, the vertical gradient. The offsets from the workspace
centre are fractions of the half range, the same dead zone applied to the deflection's size
in the ball, and the gradient at most the limit (a deflection beyond the ball is scaled onto
it). The haptic loop keeps the 2-D mapping's spring (to the neutral position, in all three
axes as before); the guide force pulls in the plane only, so ``--haptics guide`` is refused
in a 3-D network.

``FalconInput3D`` and ``MockFalconInput3D`` are the Falcon inputs (``--input falcon``,
``mock``) with that mapping.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from swarmcli.device.falcon.grip import GripMapping
from swarmcli.device.falcon.input import FalconInput, HapticSettings, MockFalconInput
from swarmcli.errors import ParameterError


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


def _check_haptics(settings: HapticSettings) -> None:
    if settings.mode == "guide":
        raise ParameterError("--haptics guide in a 3-D network; allowed: spring or off (the "
                             "guide pulls in the x-y plane only)")


class FalconInput3D(FalconInput):
    """``--input falcon`` in a 3-D network."""

    dims = 3

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(),
                 **options):
        _check_haptics(settings)
        super().__init__(limit_T_per_m, settings, **options)
        self.mapping = GripMapping3D(self.limit)


class MockFalconInput3D(MockFalconInput):
    """``--input mock`` (the Falcon on the fake backend) in a 3-D network."""

    dims = 3

    def __init__(self, limit_T_per_m: float, settings: HapticSettings = HapticSettings(),
                 **options):
        _check_haptics(settings)
        super().__init__(limit_T_per_m, settings, **options)
        self.mapping = GripMapping3D(self.limit)
