"""The validation figure (paper Fig. 6): time to travel 1 mm against the gradient, per field."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

from swarmcli.errors import ParameterError
from swarmcli.plots import pyplot, save_figure

FORMATS = (".png", ".svg", ".pdf")


def check_figure_path(path: str | Path, option: str = "--plot") -> Path:
    """A figure path with a known extension in an existing folder, else ParameterError."""
    path = Path(path)
    if path.suffix.lower() not in FORMATS:
        raise ParameterError(f"{option} {path}: unknown figure type {path.suffix or '(none)'!r}; "
                             f"allowed: {', '.join(FORMATS)}")
    if not path.parent.is_dir():
        raise ParameterError(f"{option} {path}: folder {path.parent} does not exist")
    return path


def check_figure_output(path: str | Path, force: bool, inputs: Iterable[str | Path | None] = (),
                        option: str = "--plot") -> Path:
    """A figure path that may be written: ``check_figure_path``, not one of the command's
    ``inputs`` nor an HDF5 file (--force or not), and not an existing file unless ``force``."""
    from swarmcli.fileio import check_new_output, refuse_hdf5_as_output, refuse_input_as_output

    path = check_figure_path(path, option)
    refuse_input_as_output(path, inputs, option)
    refuse_hdf5_as_output(path, "a figure", "choose another file")
    check_new_output(path, option, kind="a picture file", force=force)
    return path


def plot_validation(path: str | Path, points, distance_mm: float = 1.0, title: str = "",
                    fitted=None) -> None:
    """One line per field (simulated), measured points with SD error bars where given, and,
    when ``fitted`` points are given, the fitted model as dashed lines."""
    path = check_figure_path(path)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4), dpi=130)
    fields = sorted({p.field_mT for p in points})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, b in enumerate(fields):
        colour = colours[k % len(colours)]
        own = sorted((p for p in points if p.field_mT == b), key=lambda p: p.gradient_mT_per_m)
        ax.plot([p.gradient_mT_per_m for p in own], [p.simulated_s for p in own], "-o",
                color=colour, markersize=3.5, label=f"simulated, {b:g} mT")
        if fitted is not None:
            mine = sorted((p for p in fitted if p.field_mT == b),
                          key=lambda p: p.gradient_mT_per_m)
            ax.plot([p.gradient_mT_per_m for p in mine], [p.simulated_s for p in mine], "--",
                    color=colour, linewidth=1.0, label=f"fitted, {b:g} mT")
        measured = [p for p in own if p.experiment_s is not None and math.isfinite(p.experiment_s)]
        if measured:
            sd = [p.sd_s if p.sd_s is not None else 0.0 for p in measured]
            ax.errorbar([p.gradient_mT_per_m for p in measured],
                        [p.experiment_s for p in measured],
                        yerr=sd if any(sd) else None, fmt="s", color=colour, markersize=4.5,
                        markerfacecolor="white", capsize=3, label=f"measured, {b:g} mT")
    ax.set_xlabel("magnetic gradient (mT/m)")
    ax.set_ylabel(f"time to travel {distance_mm:g} mm (s)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"time to travel {distance_mm:g} mm in free space", fontsize=10)
    save_figure(fig, path, f"--plot {path}", bbox_inches="tight")
