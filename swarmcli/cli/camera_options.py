"""``swarm steer --camera SOURCE``'s options: the source, ``swarm track``'s scale and tracking
options, ``--assimilate SECONDS``; checked before anything is set up, the feed opened last.

The options are added to ``steer`` by ``with_camera_options`` (as the trial options are);
``camera_request`` checks them (one line, exit 2: ``--assimilate`` or a tracking option without
``--camera``, a value out of range, ``--assimilate`` on the GPU) and ``open_feed`` opens the
source inside the command's ExitStack, before the log: a camera that cannot be opened leaves
nothing behind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import _with_options
from swarmcli.errors import ParameterError

CAMERA = "Camera (the real swarm beside the simulated one)"
MAX_ASSIMILATE_S = 1e6


def _option(*decls: str, help: str, kind: Any = str | None):
    return Annotated[kind, typer.Option(*decls, help=help, rich_help_panel=CAMERA,
                                        show_default=False)]


CAMERA_OPTIONS: dict[str, Any] = {
    "camera": _option("--camera", help="track the real swarm live beside the simulation: a "
                      "camera index (0, 1, ...), a video file (or folder of frames) or a "
                      "stream URL (rtsp://...); headless: a video, its frame at each trial "
                      "time"),
    "assimilate": _option("--assimilate", kind=float | None, help="re-seed the chains still "
                          "in the network from the tracked particles every SECONDS of trial "
                          "time (needs --camera)"),
    "camera_fps": _option("--camera-fps", kind=float | None, help="the camera's frame rate "
                          "[default: the source's own]"),
    "mm_per_px": _option("--mm-per-px", kind=float | None, help="the camera's scale: mm per "
                         "pixel (swarm track's; the network must be made from its frame)"),
    "scale_bar": _option("--scale-bar", help="the scale from two pixels a known distance "
                         "apart: X0,Y0,X1,Y1:MM"),
    "register": _option("--register", help="camera pixels to network mm: COL,ROW:X,Y;... "
                        "(3+: affine, 4+: homography)"),
    "register_model": _option("--register-model", help="affine | homography"),
    "background": _option("--background", help="median | first | an image file [default: "
                          "median: of a video's frames, or a camera's first 41]"),
    "flat_field": _option("--flat-field/--no-flat-field", kind=bool | None,
                          help="divide the contrast by the background (uneven light)"),
    "roi": _option("--roi", help="region tracked x0,y0,x1,y1 in pixels (from the top-left)"),
    "mask": _option("--mask", help="an image of the frame's size: white is the region "
                    "tracked"),
    "threshold": _option("--threshold", kind=float | None, help="contrast threshold in grey "
                         "levels of 255 [default: Otsu's, per frame]"),
    "dark": _option("--dark/--bright", kind=bool | None, help="particles darker (default) or "
                    "brighter than the background"),
    "min_area": _option("--min-area", kind=int | None, help="blobs smaller than this many "
                        "pixels are specks [default: 4]"),
}


def with_camera_options(command):
    """The command with CAMERA_OPTIONS in the place of its parameter ``camera_values``."""
    return _with_options(command, CAMERA_OPTIONS, "camera_values")


@dataclass(frozen=True)
class CameraRequest:
    spec: Any  # experiment.live.CameraSpec
    assimilate_s: float | None


def camera_request(values: dict[str, Any] | None, settings) -> CameraRequest | None:
    """The camera the options ask for, checked (see the module); None without --camera."""
    v = dict(values or {})
    source = v.pop("camera")
    assimilate = v.pop("assimilate")
    if source is None:
        given = ["--" + (k if k != "dark" else "dark" if x else "bright").replace("_", "-")
                 for k, x in v.items() if x is not None]
        if assimilate is not None:
            given.insert(0, "--assimilate")
        if given:
            raise ParameterError(f"{given[0]} needs --camera SOURCE (the camera whose frames "
                                 "it is about)")
        return None
    if not source.strip():
        raise ParameterError("--camera ''; allowed: a camera index, a video file or a stream "
                             "URL")
    if assimilate is not None:
        if not (math.isfinite(assimilate) and 0 < assimilate <= MAX_ASSIMILATE_S):
            raise ParameterError(f"--assimilate {assimilate:g}; allowed: seconds above 0 and "
                                 f"at most {MAX_ASSIMILATE_S:g}")
        if settings.backend != "cpu":
            raise ParameterError(f"--assimilate with --backend {settings.backend}; allowed: "
                                 "--backend cpu (the chains are moved on the host)")
    fps = v.pop("camera_fps")
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise ParameterError(f"--camera-fps {fps:g}; allowed: a frame rate above 0")
    if v["threshold"] is not None and not 0.0 < v["threshold"] < 255.0:
        raise ParameterError(f"--threshold {v['threshold']:g}; allowed: grey levels above 0 "
                             "and below 255")
    if v["min_area"] is not None and v["min_area"] < 1:
        raise ParameterError(f"--min-area {v['min_area']}; allowed: a number of pixels >= 1")
    from swarmcli.cli.track import _roi
    from swarmcli.experiment.live import CameraSpec
    from swarmcli.experiment.track import TrackOptions

    track = {k: v[k] for k in ("background", "flat_field", "mask", "threshold", "dark")
             if v[k] is not None}
    if v["min_area"] is not None:
        track["min_area_px"] = v["min_area"]
    for name in ("mask", "background"):
        if name in track and track[name] not in ("median", "first") and not Path(
                track[name]).is_file():
            raise ParameterError(f"--{name} {track[name]}: no such image file")
    options = TrackOptions(roi=_roi(v["roi"]), **track)
    spec = CameraSpec(source, options, v["mm_per_px"], v["scale_bar"], v["register"],
                      v["register_model"], fps)
    if not any(x is not None for x in (spec.mm_per_px, spec.scale_bar, spec.register)):
        raise ParameterError("--camera needs the camera's scale: --register COL,ROW:X,Y;... "
                             "(pixels to the network's mm), --mm-per-px or --scale-bar")
    return CameraRequest(spec, assimilate)


def open_feed(stack, request: CameraRequest | None, settings, live: bool):
    """The camera's feed, open in ``stack`` (closed with it), its frame checked against the
    network; None without a camera."""
    if request is None:
        return None
    from swarmcli.experiment.live import VideoFeed, check_frame, probe
    from swarmcli.experiment.live_feed import LiveFeed

    frames = probe(request.spec)  # a source that cannot be opened: one line, nothing started
    if settings.flow_field is None or "network" in settings.given:
        from swarmcli.core.network.vessels import load_network

        check_frame(request.spec, frames.height, load_network(settings.network))
    feed = stack.enter_context(LiveFeed(request.spec) if live else VideoFeed(request.spec))
    about = feed.describe()
    typer.echo(f"swarm: camera {request.spec.source} ({about['width']}x{about['height']} at "
               f"{about['fps']:g} fps)", err=True)
    return feed
