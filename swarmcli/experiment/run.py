"""One video into one experiment log: frames, scale, tracking, summary, file (and preview)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from swarmcli.device.camera import open_frames
from swarmcli.experiment import scale as scales
from swarmcli.experiment.track import Track, TrackOptions, summary, track

if TYPE_CHECKING:
    from swarmcli.core.network.vessels import Network


def registered_network(network: str | None, goal: str | None, register: str | None
                       ) -> Network | None:
    """The network ``--network`` names (a shipped name or a file), checked with its ``--goal``
    and against the registration that places it; None without one."""
    from swarmcli.errors import TrackError

    if network is None:
        if goal is not None:
            raise TrackError(f"--goal {goal} needs --network: the outlets are the network's")
        return None
    from swarmcli.core.network.vessels import load_network

    if register is None:
        raise TrackError(f"--network {network} needs --register COL,ROW:X,Y;... (the video's "
                         "pixels to the network's mm); a plain scale does not place the "
                         "vessels")
    net = load_network(network)
    if goal is not None:
        net.check_goal(goal)
    return net


def track_video(video: str | Path, out: Path, options: TrackOptions, *,
                mm_per_px: float | None = None, scale_bar: str | None = None,
                register: str | None = None, register_model: str | None = None,
                fps: float | None = None, plot: Path | None = None,
                progress: Callable[[int, int | None], None] | None = None,
                network: str | None = None, goal: str | None = None
                ) -> tuple[Track, dict]:
    """Track ``video`` into the experiment log ``out`` (and the preview ``plot``); returns the
    track and its summary. With ``network`` (a shipped name or a network file, registered by
    ``register``), each frame's shares of the vessels and outlets too. Nothing is written
    when any step fails."""
    from swarmcli._version import __version__
    from swarmcli.replay.experiment import sha256_of, write_experiment

    net = registered_network(network, goal, register)
    frames = open_frames(video, fps)
    px = scales.choose(frames.height, mm_per_px, scale_bar, register, register_model)
    total = frames.estimated_count
    tr = track(frames, px, options,
               None if progress is None else (lambda k: progress(k + 1, total)),
               network=net, goal=goal)
    info = summary(tr)
    attrs = {
        "swarm_version": __version__,
        "video_name": frames.path.name, "video_path": str(frames.path.resolve()),
        "video_kind": frames.kind, "video_width": frames.width,
        "video_height": frames.height, "video_frames": int(tr.first_frame + len(tr.time_s)),
        "video_fps": frames.fps, "video_codec": frames.codec,
        "video_sha256": sha256_of(frames.path),
        "tracking": options.describe(), "scale": px.describe(), "summary": info,
    }
    arrays = {"time": tr.time_s, "centroid": tr.centroid_mm, "centroid_px": tr.centroid_px,
              "area": tr.area_mm2, "spread": tr.spread_mm, "orientation": tr.orientation_deg,
              "blobs": tr.blobs, "detected": tr.detected, "threshold": tr.threshold,
              "noise": tr.noise}
    if tr.vessels is not None:
        arrays.update(vessel_share=tr.vessel_share, outlet_share=tr.outlet_share)
        attrs["network"] = {**tr.vessels.describe(), "text": tr.vessels.network.text}
    images = {name: None if a is None else np.asarray(a, np.float32) / 255  # grey 0-1
              for name, a in (("background", tr.background), ("first", tr.first_image),
                              ("last", tr.last_image))}
    write_experiment(out, arrays, attrs, images, tr.masks, tr.region)
    if plot is not None:
        from swarmcli.plots.track import track_preview

        track_preview(tr, info, plot)
    return tr, info
