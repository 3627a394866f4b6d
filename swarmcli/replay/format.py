"""The session-log format v1 as data: names, dtypes, units, fill values, encodings, states.

``schemas/log-v1.md`` is the written spec; this module is its single source in code. The
writer creates exactly these datasets, the reader and ``swarm check`` expect exactly these.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

FORMAT_NAME = "swarm-log"
FORMAT_VERSION = 1
# A session steered through a rig's coils (swarm steer --rig) is version 3 (log-v3.md): v1 and
# the per-frame coil currents and realised field, and the rig attribute. Version 2 is the
# experiment log (log-v2.md, replay.experiment). Session readers take SESSION_VERSIONS.
RIG_VERSION = 3
# A session in a 3-D network (log-v4.md): v1 with positions (N, 3) and gradients (3,), the
# positions' offset_um (3,), and the network attribute a version-2 (3-D) network.
TUBES_VERSION = 4
SESSION_VERSIONS = (FORMAT_VERSION, RIG_VERSION, TUBES_VERSION)

# The file's life: "recording" from creation until a clean close, then "closed";
# a repaired copy written by ``swarm recover`` says "recovered".
STATES = ("recording", "closed", "recovered")
STATE_DTYPE = "S16"

CHUNK_FRAMES = 20  # frames per chunk along time: 1 s at 20 Hz
MAX_CHUNK_BYTES = 1 << 20  # a chunk of positions holds at most this many bytes
GZIP_LEVEL = 4
MAX_DELAY_S = 1.0  # a frame waits at most this long (wall time) in the writer's buffer

# Positions are integers: micrometres relative to an integer offset (dataset attribute
# offset_um), int16 when every position of the network fits in +-32 mm of the offset.
POSITION_SCALE_M = 1e-6
INT16_REACH_UM = 32_000
POSITION_MISSING = {"int16": np.iinfo(np.int16).min, "int32": np.iinfo(np.int32).min}
STATUS_MISSING = -1
ACTIVE, INLET, FIRST_OUTLET = 0, 1, 2  # statuses, as in the engine
# Trials: /frames/trial numbers every frame's trial from 1; 0 (the fill) marks a missing value.
TRIAL_MISSING = 0
MAX_TRIAL = int(np.iinfo(np.int16).max)

KIND_LEN = 16
TEXT_LEN = 240
EVENT_DTYPE = np.dtype([("time", "<f8"), ("wall_time", "<f8"), ("kind", f"S{KIND_LEN}"),
                        ("text", f"S{TEXT_LEN}")])
EXIT_DTYPE = np.dtype([("particle", "<i4"), ("time", "<f8"), ("outlet", "<i2")])
EXIT_INLET = -1  # the exits table's outlet for a particle that left through the inlet
TABLE_CHUNK = 256
SUMMARY_CHUNK = 4096
KIND_PATTERN = re.compile(r"^[a-z][a-z0-9-]*$")
# Kinds this version writes; readers accept any kind that matches KIND_PATTERN.
EVENT_KINDS = ("trial-start", "trial-stop", "pause", "resume", "marker", "overrun",
               "device-lost", "signal", "close", "recovered", "note", "assimilate",
               "assimilate-skip", "camera-end", "camera-lost")
MAX_LABEL_CHARS = 200
MAX_NOTE_CHARS = 10_000


@dataclass(frozen=True)
class FrameField:
    """One per-frame dataset of /frames: its dtype, the shape of one frame, units, fill."""

    name: str
    dtype: str
    shape: tuple  # per frame; "N" stands for the number of particles
    units: str
    fill: float | int
    doc: str

    def frame_shape(self, particles: int) -> tuple[int, ...]:
        return tuple(particles if s == "N" else s for s in self.shape)


def frame_fields(position_dtype: str = "int16", dims: int = 2) -> tuple[FrameField, ...]:
    """The datasets of /frames, in the order the writer writes them (time last); ``dims`` 3:
    a version-4 log's (positions (x, y, z), gradient (GX, GY, GZ))."""
    nan = math.nan
    axes = "x, y" if dims == 2 else "x, y, z"
    return (
        FrameField("positions", position_dtype, ("N", dims), "um",
                   POSITION_MISSING[position_dtype],
                   f"particle positions ({axes}): value + offset_um gives micrometres"),
        FrameField("status", "int16", ("N",), "", STATUS_MISSING,
                   "per particle: 0 active, 1 left by the inlet, 2 + j left by outlet j"),
        FrameField("trial", "int16", (), "", TRIAL_MISSING,
                   "1-based number of the trial the frame belongs to; non-decreasing"),
        FrameField("gradient", "float64", (dims,), "mT/m", nan,
                   f"commanded gradient ({axes}) of the major step that ended at time"),
        FrameField("device_position", "float32", (3,), "m", nan,
                   "raw device position (x, y, z); NaN without a device"),
        FrameField("device_buttons", "uint8", (), "", 0, "device buttons, bit i = button i"),
        FrameField("device_force", "float32", (3,), "N", nan,
                   "force sent to the device (x, y, z); NaN without a device"),
        FrameField("wall_time", "float64", (), "s", nan,
                   "wall time since the writer opened the file"),
        FrameField("time", "float64", (), "s", nan, "simulated time of the frame"),
    )


FRAME_NAMES = tuple(f.name for f in frame_fields())
# Written only where the inlet speed changes in time (a pulsatile inflow, --pulse)
INLET_SPEED = FrameField("inlet_speed", "float64", (), "m/s", math.nan,
                         "inlet centre-line flow speed at the frame's time")
COIL_CURRENTS, RIG_FIELD, RIG_SATURATED = "coil_currents", "rig_field", "rig_saturated"
RIG_NAMES = (COIL_CURRENTS, RIG_FIELD, RIG_SATURATED)
# A session with a camera beside it (swarm steer --camera, schemas/log-camera.md): what the
# tracker saw per major frame, in every version (optional datasets, as inlet_speed is)
CAMERA_FRAME, CAMERA_TIME = "camera_frame", "camera_time"
TRACKED_CENTROID, TRACKED_SPREAD, TRACKED_BLOBS = ("tracked_centroid", "tracked_spread",
                                                   "tracked_blobs")
CAMERA_NAMES = (CAMERA_FRAME, CAMERA_TIME, TRACKED_CENTROID, TRACKED_SPREAD, TRACKED_BLOBS)
OPTIONAL_FRAME_NAMES = (INLET_SPEED.name, *RIG_NAMES, *CAMERA_NAMES)


def rig_fields(coils: int) -> tuple[FrameField, ...]:
    """The frame datasets of a version-3 log (a rig of ``coils`` coils)."""
    nan = math.nan
    return (
        FrameField(COIL_CURRENTS, "float64", (coils,), "A", nan,
                   "coil currents of the major step that ended at time (their mean over it), "
                   "in the order of the rig attribute's coils"),
        FrameField(RIG_FIELD, "float64", (3,), "mT", nan,
                   "field (x, y, z) those currents make at the centroid of the chains still "
                   "in the network (NaN: none is)"),
        FrameField(RIG_SATURATED, "int8", (), "", -1,
                   "1: the step's request drove a coil to the current limit, 0: it did not, "
                   "-1: not known (a trial's start frame)"),
    )


def camera_fields() -> tuple[FrameField, ...]:
    """The frame datasets of a session with a camera (schemas/log-camera.md)."""
    nan = math.nan
    return (
        FrameField(CAMERA_FRAME, "int32", (), "", -1,
                   "index of the camera frame the major step used (from 0, the first frame "
                   "the camera gave); -1: none yet"),
        FrameField(CAMERA_TIME, "float64", (), "s", nan,
                   "that frame's time on the camera's clock (a video's frame time)"),
        FrameField(TRACKED_CENTROID, "float64", (2,), "mm", nan,
                   "tracked centre of mass (x, y) in the network's mm; NaN: nothing seen"),
        FrameField(TRACKED_SPREAD, "float64", (2,), "mm", nan,
                   "tracked spread: the major and minor axis as standard deviations"),
        FrameField(TRACKED_BLOBS, "int32", (), "", -1,
                   "particles (blobs) the tracker found in the frame; -1: no frame"),
    )

# Root attributes: name -> (python type, meaning). JSON-valued ones are strings.
ROOT_ATTRS: dict[str, tuple[type, str]] = {
    "format": (str, f"always {FORMAT_NAME!r}"),
    "format_version": (int, f"always {FORMAT_VERSION}"),
    "software_version": (str, "version of swarm that wrote the file"),
    "created_utc": (str, "creation time, ISO 8601 UTC"),
    "mode": (str, "headless | real-time | live | sweep: who drove the session"),
    "particles": (int, "number of particle chains N"),
    "network_name": (str, "network name"),
    "network_source": (str, "builtin:NAME or the network file's path"),
    "network": (str, "the network file's content, verbatim (JSON, schemas/network-v1.md)"),
    "network_sha256": (str, "SHA-256 of network (hex)"),
    "outlets": (list, "outlet names in order; status 2 + j is outlet j"),
    "goal": (str, "goal outlet"),
    "start": (str, "start configuration or region"),
    "seed": (int, "seed of the start positions"),
    "parameters": (str, "JSON object: every parameter, user keys and units"),
    "parameter_units": (str, "JSON object: parameter key -> unit"),
    "major_period_s": (float, "simulated time of one major step (s)"),
    "flow_model": (str, "flow model name"),
    "flow_inlet_speed_m_per_s": (float, "inlet centre-line flow speed (m/s)"),
    "flow_key": (str, "cache key of the flow field (empty for analytic fields)"),
    "flow_info": (str, "JSON object: summary of the flow field"),
    "input": (str, "the input as given (--input)"),
    "input_kind": (str, "none | constant | script | keyboard | falcon | autopilot"),
    "participant": (str, "participant label (may be empty)"),
    "trial": (str, "trial label (may be empty)"),
    "note": (str, "free-text note (may be empty)"),
}
OPTIONAL_ROOT_ATTRS: dict[str, tuple[type, str]] = {
    "rig": (str, "version 3 only: JSON object: the rig steered through (source, form, sha256, "
                 "name, coils, max_current_A, coil_tau_s, target, allow_extrapolation, "
                 "placement)"),
    "camera": (str, "sessions with a camera (log-camera.md): JSON object: the source, its "
                    "frame size and rate, the tracking options, the scale, assimilate_s"),
    "recovered_from": (str, "recovered files only: path of the damaged file"),
    "recovered_utc": (str, "recovered files only: when swarm recover wrote this copy"),
}


def position_dtype(bounds_m: tuple[float, ...]) -> tuple[str, tuple[int, ...]]:
    """The integer type and offset (um) for positions inside bounds (minx, miny, maxx, maxy;
    in 3-D minx, miny, minz, maxx, maxy, maxz)."""
    d = len(bounds_m) // 2
    lo, hi = bounds_m[:d], bounds_m[d:]
    offset = tuple(round((a + b) / 2 / POSITION_SCALE_M) for a, b in zip(lo, hi, strict=True))
    reach = max(b - a for a, b in zip(lo, hi, strict=True)) / 2 / POSITION_SCALE_M
    return ("int16" if reach <= INT16_REACH_UM else "int32"), offset


def encode_positions(positions_m: np.ndarray, offset_um: tuple[int, int], dtype: str,
                     out: np.ndarray) -> None:
    """Round positions (m) to integer micrometres minus offset into out, clipped, never wrapped."""
    info = np.iinfo(dtype)
    um = positions_m / POSITION_SCALE_M - np.asarray(offset_um, dtype=np.float64)
    np.rint(um, out=um)
    # The missing-value sentinel (the type's minimum) is never written as data.
    np.clip(um, info.min + 1, info.max, out=um)
    out[...] = um


def decode_positions(raw: np.ndarray, offset_um) -> np.ndarray:
    """Positions in metres from the stored integers."""
    return (raw.astype(np.float64) + np.asarray(offset_um, dtype=np.float64)) * POSITION_SCALE_M


def status_labels(outlets: list[str] | tuple[str, ...]) -> list[str]:
    """Name of each status code: active, inlet, then the outlets."""
    return ["active", "inlet", *outlets]


def clean_text(text: str, limit: int) -> bytes:
    """UTF-8 bytes of text, cut at limit bytes on a character boundary."""
    data = str(text).encode("utf-8")
    if len(data) <= limit:
        return data
    return data[:limit].decode("utf-8", errors="ignore").encode("utf-8")
