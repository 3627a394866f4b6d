"""``swarm export``: a log's positions, inputs, exits and events as CSV files or one .npz.

CSV (for MATLAB ``readtable`` and pandas ``read_csv``) goes to a folder: positions.csv (one row
per particle and frame), inputs.csv (one row per frame), exits.csv, events.csv and meta.json
(root attributes and summary); a log of several trials gets a last column ``trial`` in
positions.csv and inputs.csv (a single-trial log's CSV files are as before). NPZ
(``numpy.load``, no pickles) holds the same as arrays, ``trial`` always.
Both are written block by block, so a large log needs little memory.
"""

from __future__ import annotations

import csv
import json
import zipfile
from pathlib import Path

import numpy as np

from swarmcli.errors import LogFileError
from swarmcli.replay import format as fmt
from swarmcli.replay.reader import LogReader

FORMATS = ("csv", "npz")
CSV_FILES = ("positions.csv", "inputs.csv", "exits.csv", "events.csv", "meta.json")
POSITION_COLUMNS = "frame,time_s,particle,x_mm,y_mm,status"
INPUT_COLUMNS = ("frame,time_s,wall_time_s,gx_mT_per_m,gy_mT_per_m,device_x_m,device_y_m,"
                 "device_z_m,buttons,force_x_N,force_y_N,force_z_N")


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
    with LogReader(path) as log:
        out = Path(output) if output is not None else default_output(log.path, kind)
        taken = [out / n for n in CSV_FILES] if kind == "csv" and out.is_dir() else [out]
        taken = [p for p in taken if p.exists()]
        if taken and not force:
            raise LogFileError(f"{taken[0]} exists already; choose another output or add --force")
        if kind == "csv" and out.exists() and not out.is_dir():
            raise LogFileError(f"{out} is a file; CSV export writes a folder")
        if kind == "csv":
            return out, _csv(log, out, every)
        return out, _npz(log, out, every)


def _meta(log: LogReader) -> dict:
    return {"attributes": log.attrs, "state": log.state, "summary": log.summary}


def _csv(log: LogReader, out: Path, every: int) -> list[str]:
    out.mkdir(parents=True, exist_ok=True)
    n = log.particles
    several = len(log.spans()) > 1  # then a last column: the trial
    tail = [",trial"] if several else [""]
    with (open(out / "positions.csv", "w", newline="") as pos,
          open(out / "inputs.csv", "w", newline="") as inp):
        pos.write(POSITION_COLUMNS + tail[0] + "\n")
        inp.write(INPUT_COLUMNS + tail[0] + "\n")
        for idx, b in _blocks(log, every):
            xy = fmt.decode_positions(b["positions"], log.offset_um) * 1e3
            f = len(idx)
            trial = [np.repeat(b["trial"], n)] if several else []
            table = np.column_stack([
                np.repeat(idx, n), np.repeat(b["time"], n), np.tile(np.arange(n), f),
                xy.reshape(-1, 2), b["status"].reshape(-1), *trial])
            np.savetxt(pos, table, delimiter=",",
                       fmt=["%d", "%.6f", "%d", "%.3f", "%.3f", "%d"] + ["%d"] * several)
            rows = np.column_stack([idx, b["time"], b["wall_time"], b["gradient"],
                                    b["device_position"], b["device_buttons"],
                                    b["device_force"], *([b["trial"]] if several else [])])
            np.savetxt(inp, rows, delimiter=",",
                       fmt=["%d", "%.6f", "%.6f"] + ["%.6g"] * 5 + ["%d"] + ["%.6g"] * 3
                       + ["%d"] * several)
    labels = ["inlet", *log.outlets]
    with open(out / "exits.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["particle", "time_s", "outlet"])
        for r in log.exits():
            w.writerow([int(r["particle"]), f"{r['time']:.6f}", labels[int(r["outlet"]) + 1]])
    with open(out / "events.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "wall_time_s", "kind", "text"])
        for e in log.events():
            w.writerow([f"{e.time_s:.6f}", f"{e.wall_time_s:.6f}", e.kind, e.text])
    (out / "meta.json").write_text(json.dumps(_meta(log), indent=1) + "\n")
    return list(CSV_FILES)


def _blocks(log: LogReader, every: int):
    """(frame indices, block) with every k-th frame."""
    for i0, b in log.blocks():
        idx = np.arange(i0, i0 + len(b["time"]))
        keep = idx % every == 0
        if keep.any():
            yield idx[keep], {k: v[keep] for k, v in b.items()}


def _npz(log: LogReader, out: Path, every: int) -> list[str]:
    frames = len(range(0, log.frames, every))
    n = log.particles
    names = []
    tmp = out.with_name(f".{out.name}.partial")
    with zipfile.ZipFile(tmp, "w", allowZip64=True) as z:
        streams = {"time_s": ("<f8", ()), "wall_time_s": ("<f8", ()),
                   "gradient_mT_per_m": ("<f8", (2,)), "positions_mm": ("<f8", (n, 2)),
                   "status": ("<i2", (n,)), "trial": ("<i2", ()),
                   "device_position_m": ("<f4", (3,)),
                   "device_buttons": ("u1", ()), "device_force_N": ("<f4", (3,))}
        source = {"time_s": "time", "wall_time_s": "wall_time", "gradient_mT_per_m": "gradient",
                  "status": "status", "trial": "trial", "device_position_m": "device_position",
                  "device_buttons": "device_buttons", "device_force_N": "device_force"}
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
        exits, events = log.exits(), log.events()
        small = {
            "exits_particle": exits["particle"], "exits_time_s": exits["time"],
            "exits_outlet": np.array([(["inlet", *log.outlets])[int(o) + 1]
                                      for o in exits["outlet"]], dtype=str),
            "events_time_s": np.array([e.time_s for e in events]),
            "events_kind": np.array([e.kind for e in events], dtype=str),
            "events_text": np.array([e.text for e in events], dtype=str),
            "outlets": np.array(log.outlets, dtype=str),
            "meta_json": np.array(json.dumps(_meta(log))),
        }
        for name, arr in small.items():
            with z.open(name + ".npy", "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arr), allow_pickle=False)
            names.append(name)
    tmp.replace(out)
    return names
