"""What a session log records about its session: metadata, the log request, log file names.

Pure Python: the CLI and the loops build a ``SessionMeta`` (usually ``from_simulation``) and
hand it to ``logfile.SessionWriter``, which stores it as root attributes.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from swarmcli._version import __version__
from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt

MODES = ("headless", "real-time", "live", "sweep")


@dataclass(frozen=True)
class LogRequest:
    """Where to log a session (None: a new time-stamped file under ./sessions/) and the labels
    to store."""

    path: Path | None = None
    participant: str = ""
    trial: str = ""
    note: str = ""
    # large swarms (scale.py): above `threshold` chains keep `sample` chains' positions,
    # every chain's counts and exits and a density grid; `full` keeps every position
    sample: int = 2_000
    threshold: int = 20_000
    full: bool = False


@dataclass(frozen=True)
class SessionMeta:
    """Everything a log stores about its session besides the frames (see schemas/log-v1.md)."""

    network_name: str
    network_source: str
    network: str  # the network file's content
    outlets: tuple[str, ...]
    goal: str
    start: str
    seed: int
    parameters: dict[str, Any]  # Params.to_user()
    parameter_units: dict[str, str]
    major_period_s: float
    # where positions can be: (minx, miny, maxx, maxy); a 3-D session's (minx, miny, minz,
    # maxx, maxy, maxz)
    bounds_m: tuple[float, ...]
    flow_model: str = ""
    flow_inlet_speed_m_per_s: float = 0.0
    flow_key: str = ""
    flow_info: dict[str, Any] = field(default_factory=dict)
    input: str = "none"
    input_kind: str = "none"
    participant: str = ""
    trial: str = ""
    note: str = ""
    mode: str = "headless"
    created_utc: str = ""  # empty: now

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise LogFileError(f"session mode {self.mode!r} is not known; allowed: "
                               f"{', '.join(MODES)}")
        for name, limit in (("participant", fmt.MAX_LABEL_CHARS), ("trial", fmt.MAX_LABEL_CHARS),
                            ("note", fmt.MAX_NOTE_CHARS)):
            value = getattr(self, name)
            if len(value) > limit:
                raise LogFileError(f"--{name} is {len(value)} characters long; allowed: at most "
                                   f"{limit}")

    def root_attributes(self) -> dict[str, Any]:
        """The root attributes of the file, as the spec names them."""
        d = asdict(self)
        d.pop("bounds_m")
        d.update(
            format=fmt.FORMAT_NAME,
            format_version=fmt.FORMAT_VERSION,
            software_version=__version__,
            created_utc=self.created_utc or utc_now(),
            particles=int(self.parameters.get("particles", 0)),
            network_sha256=hashlib.sha256(self.network.encode()).hexdigest(),
            outlets=list(self.outlets),
            parameters=json.dumps(self.parameters, allow_nan=False),
            parameter_units=json.dumps(self.parameter_units),
            flow_info=json.dumps(self.flow_info, default=_plain, allow_nan=False),
        )
        return d

    @classmethod
    def from_attributes(cls, attrs: dict[str, Any], bounds_m) -> SessionMeta:
        """Rebuild from a file's root attributes (used by recover)."""
        keep = {k: attrs[k] for k in cls.__dataclass_fields__ if k in attrs}
        keep.update(outlets=tuple(attrs["outlets"]), parameters=json.loads(attrs["parameters"]),
                    parameter_units=json.loads(attrs["parameter_units"]),
                    flow_info=json.loads(attrs["flow_info"]), bounds_m=tuple(bounds_m))
        return cls(**keep)


def from_simulation(sim, input_spec: str = "none", input_kind: str | None = None, *,
                    participant: str = "", trial: str = "", note: str = "",
                    mode: str = "headless") -> SessionMeta:
    """The metadata of a session driven on ``sim`` (an ``engine.Simulation``)."""
    from swarmcli.core.model.params import SPECS, TEXT_PARAMS

    net = sim.network
    grid = sim.raster.grid
    pad = 1e-3  # exited chains end at most one step beyond their cap
    bounds = (grid.x0 - pad, grid.y0 - pad, grid.x0 + (grid.nx - 1) * grid.spacing + pad,
              grid.y0 + (grid.ny - 1) * grid.spacing + pad)
    flow = sim.flow
    info = dict(getattr(flow, "info", {}) or {})
    units = {s.key: s.unit for s in SPECS}
    units.update((key, "") for key in TEXT_PARAMS)
    return SessionMeta(
        network_name=net.name, network_source=net.source, network=net.text,
        outlets=tuple(net.outlets), goal=sim.goal, start=sim.start, seed=int(sim.params.seed),
        parameters=sim.params.to_user(), parameter_units=units,
        major_period_s=float(sim.params.major_period_s), bounds_m=bounds,
        flow_model=str(flow.model), flow_inlet_speed_m_per_s=float(flow.inlet_speed_m_per_s),
        flow_key=str(info.get("key", "")), flow_info=info,
        input=input_spec, input_kind=input_kind or input_spec.partition(":")[0],
        participant=participant, trial=trial, note=note, mode=mode,
    )


def from_tube_trial(trial, input_spec: str = "none", input_kind: str | None = None, *,
                    participant: str = "", trial_label: str = "", note: str = "",
                    mode: str = "headless") -> SessionMeta:
    """The metadata of a session in a 3-D network, driven on ``trial`` (an
    ``engine.tubes.TubeTrial``): a version-4 log (log-v4.md)."""
    from swarmcli.core.model.params import SPECS, TEXT_PARAMS

    net = trial.network
    pad = 1e-3  # exited chains end at most one step beyond their disc
    box = net.bounds_m()
    bounds = (*(float(v) - pad for v in box[:, 0]), *(float(v) + pad for v in box[:, 1]))
    units = {s.key: s.unit for s in SPECS}
    units.update((key, "") for key in TEXT_PARAMS)
    field = trial.field
    info = dict(getattr(field, "info", None) or {  # a CFD table's: its file, SHA-256, grid
        "kind": "resistance-network Poiseuille tubes",
        "max_speed_m_per_s": float(field.max_speed_m_per_s)})
    return SessionMeta(
        network_name=net.name, network_source=net.source, network=net.text,
        outlets=tuple(net.outlets), goal=trial.goal, start=trial.start,
        seed=int(trial.params.seed), parameters=trial.params.to_user(), parameter_units=units,
        major_period_s=float(trial.params.major_period_s), bounds_m=bounds,
        flow_model=str(getattr(field, "model", TUBE_FLOW_MODEL)),
        flow_inlet_speed_m_per_s=float(trial.params.flow_m_per_s),
        flow_key=str(info.get("key", "")), flow_info=info,
        input=input_spec, input_kind=input_kind or input_spec.partition(":")[0],
        participant=participant, trial=trial_label, note=note, mode=mode,
    )


TUBE_FLOW_MODEL = "poiseuille-tubes"  # a 3-D session's flow (flow.tube_field)


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def default_log_path(network: str, folder: str | Path = "sessions",
                     now: dt.datetime | None = None) -> Path:
    """``sessions/<YYYYmmdd-HHMMSS>-<network>.h5``, with -2, -3 ... if that name is taken."""
    stamp = (now or dt.datetime.now()).strftime("%Y%m%d-%H%M%S")
    name = re.sub(r"[^A-Za-z0-9_.-]+", "_", Path(network).stem) or "network"
    base = Path(folder) / f"{stamp}-{name}"
    path = base.with_suffix(".h5")
    k = 2
    while path.exists():
        path = Path(f"{base}-{k}.h5")
        k += 1
    return path


def _plain(value: Any) -> Any:
    """JSON for numpy scalars and arrays in flow-field info."""
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")
