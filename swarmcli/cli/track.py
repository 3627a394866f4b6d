"""``swarm track``: a lab's video of the real swarm into an experiment log."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import Goal, reports_errors
from swarmcli.errors import TrackError

IMAGE = "Image"
SCALE = "Scale and time"
VESSELS = "Vessels on video"


def _roi(text: str | None) -> tuple[int, int, int, int] | None:
    if text is None:
        return None
    try:
        x0, y0, x1, y1 = (int(v) for v in text.split(","))
    except ValueError:
        raise TrackError(f"--roi {text!r}; allowed: x0,y0,x1,y1 in whole pixels (top-left "
                         "corner, then bottom-right, excluded)") from None
    return x0, y0, x1, y1


def _start(text: str | None) -> float | str | None:
    if text is None or text == "auto":
        return text
    try:
        v = float(text)
    except ValueError:
        raise TrackError(f"--start {text!r}; allowed: seconds >= 0, or auto") from None
    if not (math.isfinite(v) and v >= 0):
        raise TrackError(f"--start {text!r}; allowed: seconds >= 0, or auto")
    return v


@reports_errors
def track(
    video: Annotated[Path, typer.Argument(
        help="a video (MP4/H.264, AVI, MOV, ...), a folder of PNG/TIFF frames, a "
        "multi-page TIFF, or a CSV table of videos (a batch)", show_default=False)],
    output: Annotated[Path, typer.Option(
        "-o", "--output", help="the experiment log to write (HDF5, schemas/log-v2.md); for "
        "a table: the folder of logs and tracks.csv", show_default=False)],
    background: Annotated[str, typer.Option(
        help="median (of frames spread over the video) | first | an image file",
        rich_help_panel=IMAGE)] = "median",
    flat_field: Annotated[bool, typer.Option(
        "--flat-field", help="divide the contrast by the background (uneven light)",
        rich_help_panel=IMAGE)] = False,
    roi: Annotated[str | None, typer.Option(
        help="region of interest x0,y0,x1,y1 in pixels (from the top-left)",
        rich_help_panel=IMAGE, show_default=False)] = None,
    mask: Annotated[str | None, typer.Option(
        help="an image of the frame's size: white is the region tracked",
        rich_help_panel=IMAGE, show_default=False)] = None,
    threshold: Annotated[float | None, typer.Option(
        help="contrast threshold in grey levels of 255 [default: Otsu's, per frame]",
        rich_help_panel=IMAGE, show_default=False)] = None,
    dark: Annotated[bool, typer.Option(
        "--dark/--bright", help="particles darker (default) or brighter than the background",
        rich_help_panel=IMAGE)] = True,
    min_area: Annotated[int, typer.Option(
        help="blobs smaller than this many pixels are specks, removed",
        rich_help_panel=IMAGE)] = 4,
    save_masks: Annotated[bool, typer.Option(
        "--save-masks", help="keep each frame's binary mask in the log (compressed)",
        rich_help_panel=IMAGE)] = False,
    mm_per_px: Annotated[float | None, typer.Option(
        help="the scale: mm per pixel", rich_help_panel=SCALE, show_default=False)] = None,
    scale_bar: Annotated[str | None, typer.Option(
        help="the scale from two pixels a known distance apart: X0,Y0,X1,Y1:MM",
        rich_help_panel=SCALE, show_default=False)] = None,
    register: Annotated[str | None, typer.Option(
        help="image-to-network points COL,ROW:X,Y;... (3+: affine, 4+: homography)",
        rich_help_panel=SCALE, show_default=False)] = None,
    register_model: Annotated[str | None, typer.Option(
        help="affine | homography [default: homography from 4 points]",
        rich_help_panel=SCALE, show_default=False)] = None,
    fps: Annotated[float | None, typer.Option(
        help="frames per second [default: the container's]", rich_help_panel=SCALE,
        show_default=False)] = None,
    start: Annotated[str | None, typer.Option(
        help="seconds, or auto: where the swarm begins to move [default: the first frame "
        "with particles]", rich_help_panel=SCALE, show_default=False)] = None,
    end: Annotated[float | None, typer.Option(
        help="seconds [default: the last frame with particles]", rich_help_panel=SCALE,
        show_default=False)] = None,
    network: Annotated[str | None, typer.Option(
        "--network", help="tree5, straight, y or a network file (JSON) that --register "
        "places on the video: each frame's share of the particles in each vessel and "
        "outlet, and the goal's share at the end", rich_help_panel=VESSELS,
        show_default=False)] = None,
    goal: Goal = None,
    plot: Annotated[Path | None, typer.Option(
        help="a preview PNG: first and last frame, the threshold, the track",
        show_default=False)] = None,
    force: Annotated[bool, typer.Option("--force", help="replace existing outputs")] = False,
    workers: Annotated[int | None, typer.Option(
        help="a table's videos tracked in parallel [default: the cores]",
        show_default=False)] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON.")] = False,
) -> None:
    """Track the swarm in a video: per frame its centre of mass, area, spread and blobs, into
    an experiment log; print the distance, time per mm and a line fit's speed."""
    from swarmcli.experiment.run import track_video
    from swarmcli.experiment.track import TrackOptions
    from swarmcli.fileio import check_new_output, refuse_input_as_output, same_file

    options = TrackOptions(background=background, flat_field=flat_field, roi=_roi(roi),
                           mask=mask, threshold=threshold, dark=dark, min_area_px=min_area,
                           save_masks=save_masks, start_s=_start(start), end_s=end)
    if video.suffix.lower() == ".csv":
        _batch(video, output, options, force, workers, plot,
               {"mm_per_px": mm_per_px, "scale_bar": scale_bar, "register": register,
                "register_model": register_model, "fps": fps, "network": network,
                "goal": goal})
        return
    if workers is not None:
        raise TrackError("--workers is for a table of videos; one video is tracked in one "
                         "process")
    inputs = [video, mask, None if background in ("median", "first") else background]
    refuse_input_as_output(output, inputs, "--output", error=TrackError)
    check_new_output(output, "--output", kind="an experiment log", example="exp.h5",
                     force=force, error=TrackError)
    if plot is not None:
        refuse_input_as_output(plot, inputs, "--plot", error=TrackError)
        if same_file(plot, output):
            raise TrackError(f"--plot {plot} is the --output log; allowed: another file")
        check_new_output(plot, "--plot", kind="a PNG", example="track.png", force=force,
                         error=TrackError)
    progress = None
    if sys.stderr.isatty():
        def progress(k: int, total: int | None) -> None:
            if k % 25 == 0:
                of = f" of about {total}" if total else ""
                sys.stderr.write(f"\rswarm track: frame {k}{of}")
                sys.stderr.flush()
    _, info = track_video(video, output, options, mm_per_px=mm_per_px, scale_bar=scale_bar,
                          register=register, register_model=register_model, fps=fps,
                          plot=plot, progress=progress, network=network, goal=goal)
    if progress is not None:
        sys.stderr.write("\n")
    if as_json:
        typer.echo(json.dumps(info, allow_nan=False))
        return
    tpm, fit = info["time_per_mm_s"], info["fit_time_per_mm_s"]
    typer.echo(f"{info['video']}: {info['frames']} frames at {info['fps']:g} fps, particles "
               f"in {info['detected_frames']}; from {info['start_s']:.2f} s to "
               f"{info['end_s']:.2f} s")
    typer.echo(f"  centre of mass moved {info['distance_mm']:.3f} mm in "
               f"{info['duration_s']:.2f} s: "
               + (f"{tpm:.3f} s per mm" if tpm else "no motion"))
    if fit:
        typer.echo(f"  line fit: {info['fit_speed_mm_s']:.4f} mm/s (SE "
                   f"{info['fit_speed_se_mm_s']:.2g}, r^2 {info['fit_r2']:.4f}), "
                   f"{fit:.3f} s per mm")
    shares = info.get("shares")
    if shares:
        typer.echo(f"  {shares['network']}: {_pct(shares['success_percent'])} of the "
                   f"particles' weight at the goal {shares['goal']} at {shares['at_s']:.2f} s; "
                   "outlets " + ", ".join(f"{k} {_pct(v)}" for k, v in
                                          shares["outlets_percent"].items()))
    typer.echo(f"  log: {output}" + (f"; preview: {plot}" if plot else ""))


def _pct(v: float | None) -> str:
    return "-" if v is None else f"{v:.1f}%"


def _batch(table: Path, folder: Path, options, force: bool, workers: int | None,
           plot: Path | None, scale: dict) -> None:
    """``swarm track TABLE.csv -o DIR``: every video of the table (experiment.batch)."""
    from swarmcli.errors import EXIT_FAILURE
    from swarmcli.experiment.batch import track_table

    if plot is not None:
        raise TrackError("--plot is for one video; a table's videos are drawn by swarm "
                         "validate --experiments")
    if workers is not None and workers < 1:
        raise TrackError(f"--workers {workers}; allowed: 1 or more")
    from swarmcli.experiment.run import registered_network

    registered_network(scale["network"], scale["goal"], scale["register"])  # before any row
    out, rows = track_table(table, folder, options, scale, workers=workers, force=force,
                            said=lambda line: typer.echo(f"swarm {line}", err=True))
    failed = [r for r in rows if r["error"]]
    typer.echo(f"{len(rows) - len(failed)} of {len(rows)} videos tracked into {folder}; "
               f"table: {out}")
    if failed:
        raise typer.Exit(EXIT_FAILURE)
