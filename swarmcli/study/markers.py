"""Event markers of a study run on a Lab Streaming Layer outlet (``swarm study run --lsl``),
for studies that record eye tracking or EEG alongside: the one home of pylsl (optional:
``pip install pylsl``).

Each marker is one string sample, a JSON object (``{"event": "trial_start", "order": 3,
...}``), stamped with the LSL clock (``pylsl.local_clock``) when it happens, on an irregular-
rate stream of type ``Markers`` named ``swarm-study NAME`` (source id ``swarm-study-NAME-ID``).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from swarmcli.errors import ParameterError

Markers = Callable[[dict[str, Any]], None]


def lsl_available() -> None:
    """Refuse --lsl (one line, exit 2) where pylsl is not installed."""
    try:
        import pylsl  # noqa: F401
    except ImportError:
        raise ParameterError("--lsl needs pylsl (Lab Streaming Layer), which is not "
                             "installed; allowed: pip install pylsl, or leave out --lsl"
                             ) from None


def lsl_outlet(study: str, participant: str) -> Markers:
    """A marker outlet: each event pushed at once, stamped with the LSL clock."""
    lsl_available()
    import pylsl

    info = pylsl.StreamInfo(f"swarm-study {study}", "Markers", 1, pylsl.IRREGULAR_RATE,
                            pylsl.cf_string, f"swarm-study-{study}-{participant}")
    outlet = pylsl.StreamOutlet(info)

    def send(event: dict[str, Any]) -> None:
        outlet.push_sample([json.dumps(event)], pylsl.local_clock())

    return send
