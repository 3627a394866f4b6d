"""``swarm export``: a log's positions, inputs, exits and events as CSV files or one .npz.

CSV (for MATLAB ``readtable`` and pandas ``read_csv``) goes to a folder: positions.csv (one row
per particle and frame), inputs.csv (one row per frame), both with a last column ``trial``,
exits.csv, events.csv and meta.json (root attributes, their JSON texts decoded, and summary).
NPZ (``numpy.load``, no pickles) holds the same as arrays. Both are written block by block, so
a large log needs little memory, into a temporary file or folder next to the output that is
renamed at the end (removed if the export fails). An export never writes over its input, nor
over any HDF5 file (one with a user block too: ``fileio.is_hdf5``), ``force`` or not.
"""

from __future__ import annotations

import csv
import json
import os
import zipfile
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.fileio import atomic_path, check_new_output, refuse_log_as_output
from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader

FORMATS = ("csv", "npz")
CSV_FILES = ("positions.csv", "inputs.csv", "exits.csv", "events.csv", "meta.json")
POSITION_COLUMNS = "frame,time_s,particle,x_mm,y_mm,status,trial"
INPUT_COLUMNS = ("frame,time_s,wall_time_s,gx_mT_per_m,gy_mT_per_m,device_x_m,device_y_m,"
                 "device_z_m,buttons,force_x_N,force_y_N,force_z_N,trial")
# a 3-D session's (a version-4 log): z beside x and y
POSITION_COLUMNS_3D = "frame,time_s,particle,x_mm,y_mm,z_mm,status,trial"
INPUT_COLUMNS_3D = INPUT_COLUMNS.replace("gy_mT_per_m,", "gy_mT_per_m,gz_mT_per_m,")
JSON_ATTRIBUTES = ("parameters", "parameter_units", "flow_info")  # decoded in the metadata


def default_output(log_path: Path, kind: str) -> Path:
    stem = log_path.with_suffix("")
    return Path(f"{stem}-csv") if kind == "csv" else stem.with_suffix(".npz")


def export_log(path: str | Path, kind: str, output: str | Path | None = None, *,
               every: int = 1, force: bool = False) -> tuple[Path, list[str]]:
    """Export a log; returns the output path and the names of what was written."""
    if kind not in FORMATS:
        raise LogFileError(f"export format {kind!r} is not known; allowed: {', '.join(FORMATS)}")
    if every < 1:
        raise LogFileError(f"--every {every} is not allowed; allowed: 1 or more")
    from swarmcli.replay import experiment

    if experiment.is_experiment(path):  # a tracked video: its frames table
        out = Path(output) if output is not None else default_output(Path(path), kind)
        _check_output(Path(path), out, kind, force, (experiment.CSV_NAME, "meta.json"))
        return out, experiment.export_experiment(path, kind, out, every)
    with LogReader(path) as log:
        out = Path(output) if output is not None else default_output(log.path, kind)
        _check_output(log.path, out, kind, force)
        tables = log.exits(), log.events()  # a damaged table stops the export before it starts
        if kind == "csv":
            return out, _csv(log, out, every, *tables)
        return out, _npz(log, out, every, *tables)


def _check_output(source: Path, out: Path, kind: str, force: bool,
                  files: tuple[str, ...] = CSV_FILES) -> None:
    """Refuse an output that is the input, an HDF5 file, in a missing folder, or taken."""
    taken = [out / n for n in files] if kind == "csv" and os.path.isdir(out) else [out]
    for p in dict.fromkeys([out, *taken]):  # into a folder: each file it would replace too
        refuse_log_as_output(source, p, "an export", "choose another output",
                             error=LogFileError)
    if kind == "csv" and os.path.exists(out) and not os.path.isdir(out):
        raise LogFileError(f"{out} is a file; CSV export writes a folder")
    if kind == "csv" and os.path.isdir(out) and not force:  # others' files live there
        raise LogFileError(f"output {out} is an existing folder; use --force to write the "
                           "export's files into it, or choose a new folder")
    for p in taken:  # into an existing folder (--force): each of the files it would replace
        check_new_output(p, "output" if p == out else "",
                         kind="an npz file" if kind == "npz" else "a file", force=force,
                         error=LogFileError)


def _meta(log: LogReader) -> dict:
    """Root attributes (JSON texts decoded; ``network`` stays the file's text), state, summary."""
    attrs = dict(log.attrs)
    for key in JSON_ATTRIBUTES:
        attrs[key] = json.loads(attrs[key])  # JSON objects: the reader checked
    if "rig" in attrs:  # a version-3 log
        attrs["rig"] = log.rig
    return {"attributes": attrs, "state": log.state, "summary": log.summary}


def _csv(log: LogReader, out: Path, every: int, exits: np.ndarray, events: list) -> list[str]:
    """Write the CSV files into a new folder (a temporary one, renamed at the end) or, with
    --force into an existing folder, each through a temporary of its own (others' files stay,
    and a failure leaves ours as they were)."""
    names = [*CSV_FILES, *(["counts.csv"] if log.subsampled else []),
             *(["coils.csv"] if _coils(log) else [])]
    with ExitStack() as stack:
        if out.is_dir():
            paths = {n: stack.enter_context(atomic_path(out / n, error=LogFileError))
                     for n in names}
        else:
            folder = stack.enter_context(atomic_path(out, error=LogFileError))
            folder.mkdir()
            paths = {n: folder / n for n in names}
        _csv_files(log, paths, every, exits, events)
    return names


def _csv_files(log: LogReader, paths: dict[str, Path], every: int, exits: np.ndarray,
               events: list) -> None:
    n, ids = log.columns, log.chain_ids  # a subsampled log: the sample's chains
    with (open(paths["positions.csv"], "w", newline="") as pos,
          open(paths["inputs.csv"], "w", newline="") as inp):
        d = log.dims
        pos.write((POSITION_COLUMNS if d == 2 else POSITION_COLUMNS_3D) + "\n")
        inp.write((INPUT_COLUMNS if d == 2 else INPUT_COLUMNS_3D) + "\n")
        for idx, b in _blocks(log, every):
            xy = fmt.decode_positions(b["positions"], log.offset_um) * 1e3
            f = len(idx)
            table = np.column_stack([
                np.repeat(idx, n), np.repeat(b["time"], n), np.tile(ids, f),
                xy.reshape(-1, d), b["status"].reshape(-1), np.repeat(b["trial"], n)])
            np.savetxt(pos, table, delimiter=",",
                       fmt=["%d", "%.6f", "%d", *["%.3f"] * d, "%d", "%d"])
            rows = np.column_stack([idx, b["time"], b["wall_time"], b["gradient"],
                                    b["device_position"], b["device_buttons"],
                                    b["device_force"], b["trial"]])
            np.savetxt(inp, rows, delimiter=",",
                       fmt=["%d", "%.6f", "%.6f"] + ["%.6g"] * (d + 3) + ["%d"] + ["%.6g"] * 3
                       + ["%d"])
    labels = _outlet_labels(log, exits)
    with open(paths["exits.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["particle", "time_s", "outlet"])
        for r, label in zip(exits, labels, strict=True):
            w.writerow([int(r["particle"]), f"{r['time']:.6f}", label])
    with open(paths["events.csv"], "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "wall_time_s", "kind", "text"])
        for e in events:
            w.writerow([f"{e.time_s:.6f}", f"{e.wall_time_s:.6f}", e.kind, e.text])
    paths["meta.json"].write_text(json.dumps(_meta(log), indent=1) + "\n")
    if log.subsampled:  # every chain's counts, per frame
        with open(paths["counts.csv"], "w", newline="") as fh:
            fh.write(",".join(["frame", "time_s", "trial", *fmt.status_labels(log.outlets)])
                     + "\n")
            for idx, b in _blocks(log, every):
                np.savetxt(fh, np.column_stack([idx, b["time"], b["trial"], b["counts"]]),
                           delimiter=",", fmt=["%d", "%.6f"] + ["%d"] * (1 + b["counts"].shape[1]))


    coils = _coils(log)
    if coils:  # a version-3 log: the coils' currents and the realised field, per frame
        with open(paths["coils.csv"], "w", newline="") as fh:
            fh.write(",".join(["frame", "time_s", *(f"{c}_A" for c in coils), "bx_mT", "by_mT",
                               "bz_mT", "saturated", "trial"]) + "\n")
            for idx, b in _blocks(log, every):
                np.savetxt(fh, np.column_stack([idx, b["time"], b[fmt.COIL_CURRENTS],
                                                b[fmt.RIG_FIELD], b[fmt.RIG_SATURATED],
                                                b["trial"]]),
                           delimiter=",", fmt=["%d", "%.6f"] + ["%.6g"] * (len(coils) + 3)
                           + ["%d", "%d"])


def _coils(log: LogReader) -> list[str]:
    """The coils of a version-3 log with its coil datasets ([] for others)."""
    rig = log.rig
    if rig is None or not all(k in log.frame_names for k in fmt.RIG_NAMES):
        return []
    return [str(c) for c in rig.get("coils") or []]


def _outlet_labels(log: LogReader, exits: np.ndarray) -> list[str]:
    """Each exit's outlet name ('inlet' for -1; the number where it names no outlet)."""
    names = ["inlet", *log.outlets]
    return [names[j + 1] if -1 <= j < len(log.outlets) else str(j)
            for j in exits["outlet"].astype(int).tolist()]


def _blocks(log: LogReader, every: int):
    """(frame indices, block) with every k-th frame."""
    for i0, b in log.blocks():
        idx = np.arange(i0, i0 + len(b["time"]))
        keep = idx % every == 0
        if keep.any():
            yield idx[keep], {k: v[keep] for k, v in b.items()}


def _npz(log: LogReader, out: Path, every: int, exits: np.ndarray, events: list) -> list[str]:
    with atomic_path(out, error=LogFileError) as tmp:
        return _npz_file(log, tmp, every, exits, events)


def _npz_file(log: LogReader, tmp: Path, every: int, exits: np.ndarray, events: list
              ) -> list[str]:
    frames = len(range(0, log.frames, every))
    n = log.columns  # a subsampled log: its sample's chains (``sample``), counts, density
    names = []
    with zipfile.ZipFile(tmp, "w", allowZip64=True) as z:
        streams = {"time_s": ("<f8", ()), "wall_time_s": ("<f8", ()),
                   "gradient_mT_per_m": ("<f8", (log.dims,)),
                   "positions_mm": ("<f8", (n, log.dims)),
                   "status": ("<i2", (n,)), "trial": ("<i2", ()),
                   "device_position_m": ("<f4", (3,)),
                   "device_buttons": ("u1", ()), "device_force_N": ("<f4", (3,))}
        source = {"time_s": "time", "wall_time_s": "wall_time", "gradient_mT_per_m": "gradient",
                  "status": "status", "trial": "trial", "device_position_m": "device_position",
                  "device_buttons": "device_buttons", "device_force_N": "device_force"}
        if log.subsampled:
            dens = log.dataset("density")
            streams["counts"] = ("<i4", (2 + len(log.outlets),))
            streams["density"] = (dens.dtype.str, tuple(dens.shape[1:]))
            source.update(counts="counts", density="density")
        coils = _coils(log)
        if coils:
            streams.update(coil_currents_A=("<f8", (len(coils),)), rig_field_mT=("<f8", (3,)),
                           rig_saturated=("i1", ()))
            source.update(coil_currents_A=fmt.COIL_CURRENTS, rig_field_mT=fmt.RIG_FIELD,
                          rig_saturated=fmt.RIG_SATURATED)
        for name, (dtype, shape) in streams.items():
            with z.open(name + ".npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array_header_1_0(
                    fh, {"descr": np.dtype(dtype).str, "fortran_order": False,
                         "shape": (frames, *shape)})
                for _, b in _blocks(log, every):
                    if name == "positions_mm":
                        block = fmt.decode_positions(b["positions"], log.offset_um) * 1e3
                    else:
                        block = b[source[name]]
                    fh.write(np.ascontiguousarray(block, dtype=dtype).tobytes())
            names.append(name)
        small = {
            "exits_particle": exits["particle"], "exits_time_s": exits["time"],
            "exits_outlet": np.array(_outlet_labels(log, exits), dtype=str),
            "events_time_s": np.array([e.time_s for e in events]),
            "events_wall_time_s": np.array([e.wall_time_s for e in events]),
            "events_kind": np.array([e.kind for e in events], dtype=str),
            "events_text": np.array([e.text for e in events], dtype=str),
            "outlets": np.array(log.outlets, dtype=str),
            "meta_json": np.array(json.dumps(_meta(log))),
        }
        if coils:
            small["coils"] = np.array(coils, dtype=str)
        if log.subsampled:
            small.update(sample=log.sample, density_bin_um=np.array(log.grid.bin_um),
                         density_origin_um=np.array(log.grid.origin_um))
        for name, arr in small.items():
            with z.open(name + ".npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arr), allow_pickle=False)
            names.append(name)
    return names
