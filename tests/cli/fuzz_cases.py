"""The table of the command-line fuzz (issue 29): bad invocations of every command, as a careless
user would type them, and the files they are given.

``build(folder, swarm)`` writes the fixture files (a valid session log, broken copies of it,
broken networks, an XML entity bomb, a PNG that is not one, garbage tables and configs, ...)
into ``folder`` and returns ``cases()``: each case an argv, the exit codes it may end with
(usually only 2, bad input) and the fixture files it is given, which must not change. The
argv use the fixtures' names relative to the case's working folder; ``materialise`` copies a
case's fixtures into a fresh folder of its own, so that a case that damages one cannot spoil
the next. tests/cli/test_fuzz.py runs the table.

Cases whose bad value could slip through add cheap companions (the straight network, no flow,
four chains, a tenth of a second), so that a value wrongly accepted runs a short trial and is
reported, instead of a minute of simulation.
"""

from __future__ import annotations

import json
import os
import random
import shutil
import stat
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "data"

OK, FAIL, BAD, DEVICE = 0, 1, 2, 3


@dataclass(frozen=True)
class Case:
    """One invocation: ``swarm *argv`` in a folder holding ``inputs``."""

    argv: tuple[str, ...]
    codes: frozenset[int] = frozenset({BAD})
    note: str = ""
    inputs: tuple[str, ...] = field(default=())

    @property
    def label(self) -> str:
        shown = [a if len(a) <= 40 else f"{a[:20]}...({len(a)} chars)" for a in self.argv]
        plain = [a.isascii() and a.isprintable() and a and " " not in a and ";" not in a
                 for a in shown]
        text = "swarm " + " ".join(a if ok else ascii(a)
                                  for a, ok in zip(shown, plain, strict=True))
        return f"{text}  [{self.note}]" if self.note else text


# -- fixtures -----------------------------------------------------------------------------

LONG_NAME = "x" * 300  # longer than NAME_MAX (255): ENAMETOOLONG
LONG_PATH = "/".join(["d" * 200] * 25) + "/f"  # longer than PATH_MAX (4096)
SURROGATES = "P\udced\udca0\udc80"  # the bytes ED A0 80 of a careless shell: not UTF-8
SHELL = ["; rm -rf ~", "$(touch pwned)", "`id`", "a|b&c>d", "\n", "\x1b[2J"]
UNICODE = ["\u00e9\u00e8\u2603\U0001f600", "\u202e\u0645", "\ufeff"]

BILLION_LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE svg [
 <!ENTITY a "lollollollollollollollollollol">
 <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
 <!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
 <!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
 <!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;">
 <!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">
 <!ENTITY g "&f;&f;&f;&f;&f;&f;&f;&f;&f;&f;">
 <!ENTITY h "&g;&g;&g;&g;&g;&g;&g;&g;&g;&g;">
 <!ENTITY i "&h;&h;&h;&h;&h;&h;&h;&h;&h;&h;">
]>
<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm" viewBox="0 0 10 10">
 <title>&i;</title>
 <line x1="0" y1="5" x2="10" y2="5" stroke="black" stroke-width="1"/>
</svg>
"""

XXE = """<?xml version="1.0"?>
<!DOCTYPE svg [<!ENTITY x SYSTEM "file:///etc/passwd">]>
<svg xmlns="http://www.w3.org/2000/svg" width="10mm" height="10mm" viewBox="0 0 10 10">
 <text>&x;</text><line x1="0" y1="5" x2="10" y2="5" stroke="black" stroke-width="&x;"/>
</svg>
"""

HTML = ("<!DOCTYPE html>\n<html><head><title>vessels</title></head>"
        "<body><p>Not a drawing</p><img src='vessels.png'></body></html>\n")


def _svg(width: str, height: str, view: str, line: str) -> str:
    return (f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
            f'viewBox="{view}">{line}</svg>\n')


def _network(**changes) -> dict:
    net = {"format": "swarm-network", "version": 1, "name": "fz", "units": "mm",
           "nodes": {"in": [0, 0], "out": [10, 0]},
           "vessels": [{"from": "in", "to": "out", "width": 1.0}],
           "inlet": "in", "outlets": ["out"]}
    net.update(changes)
    return {k: v for k, v in net.items() if v is not None}


def _png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(
        ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def _bomb_png(side: int) -> bytes:
    """A 1-bit greyscale PNG of side x side black pixels, a few tens of kB: a decompression
    bomb (Pillow refuses more than twice its MAX_IMAGE_PIXELS)."""
    row = b"\0" * (1 + (side + 7) // 8)
    z = zlib.compressobj(9)
    block = row * 500
    parts = [z.compress(block) for _ in range(side // 500)]
    parts.append(z.compress(row * (side % 500)))
    parts.append(z.flush())
    ihdr = struct.pack(">IIBBBBB", side, side, 1, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr)
            + _png_chunk(b"IDAT", b"".join(parts)) + _png_chunk(b"IEND", b""))


def _garble_events(f) -> None:
    events = f["events"][...]
    events["kind"] = b"\xff\xfe no kind"
    events["time"] = float("nan")
    f["events"][...] = events


def _broken_logs(folder: Path, good: bytes, rng: random.Random) -> None:
    import h5py
    import numpy as np

    (folder / "run.h5").write_bytes(good)
    (folder / "truncated.h5").write_bytes(good[: len(good) // 2])
    (folder / "header-only.h5").write_bytes(good[:96])
    (folder / "zeroed-header.h5").write_bytes(b"\0" * 512 + good[512:])
    middle = bytearray(good)
    for i in rng.sample(range(2048, len(good)), 64):
        middle[i] ^= 0xFF
    (folder / "bitflip.h5").write_bytes(bytes(middle))
    (folder / "random.h5").write_bytes(rng.randbytes(8192))
    (folder / "empty.h5").write_bytes(b"")
    (folder / "text.h5").write_text("this is not a session log\n")
    (folder / "json.h5").write_text(json.dumps(_network()))
    (folder / "dir.h5").mkdir()
    os.mkfifo(folder / "fifo.h5")
    os.symlink("loop.h5", folder / "loop.h5")
    os.symlink("nowhere/missing.h5", folder / "dangling.h5")
    with h5py.File(folder / "plain.h5", "w") as f:
        f["x"] = [1, 2, 3]
    edits = {
        "bad-network.h5": lambda f: f.attrs.__setitem__("network", "{not json"),
        "deep-network.h5": lambda f: f.attrs.__setitem__("network", "[" * 50000 + "]" * 50000),
        "nan-params.h5": lambda f: f.attrs.__setitem__(
            "parameters", f.attrs["parameters"].replace('"field": 3.0', '"field": NaN')),
        "version99.h5": lambda f: f.attrs.__setitem__("format_version", 99),
        "other-format.h5": lambda f: f.attrs.__setitem__("format", "not-swarm"),
        "recording.h5": lambda f: f["state"].write_direct(np.array(b"recording", "S16")),
        "no-positions.h5": lambda f: f.__delitem__("frames/positions"),
        "no-frames.h5": lambda f: f.__delitem__("frames"),
        "no-attrs.h5": lambda f: [f.attrs.__delitem__(k) for k in list(f.attrs)],
        "nan-times.h5": lambda f: f["frames/time"].__setitem__(slice(None), float("nan")),
        "inf-gradient.h5": lambda f: f["frames/gradient"].__setitem__(slice(None),
                                                                      float("inf")),
        "bad-summary.h5": lambda f: f["summary"].__setitem__(
            slice(None), list(rng.randbytes(f["summary"].shape[0]))),
        "bad-events.h5": _garble_events,
        "backwards-time.h5": lambda f: f["frames/time"].__setitem__(
            slice(None), f["frames/time"][...][::-1]),
    }
    for name, edit in edits.items():
        (folder / name).write_bytes(good)
        with h5py.File(folder / name, "r+") as f:
            edit(f)


def _networks(folder: Path) -> None:
    def dump(name: str, net) -> None:
        (folder / name).write_text(json.dumps(net, allow_nan=True))

    dump("net-ok.json", _network())
    dump("net-nan.json", _network(nodes={"in": [float("nan"), 0], "out": [10, 0]}))
    dump("net-inf.json", _network(nodes={"in": [0, 0], "out": [float("inf"), 0]}))
    dump("net-nan-width.json", _network(vessels=[{"from": "in", "to": "out",
                                                   "width": float("nan")}]))
    dump("net-huge.json", _network(nodes={"in": [0, 0], "out": [1e300, 0]}))
    (folder / "net-1e400.json").write_text(
        json.dumps(_network()).replace("[10, 0]", "[1e400, 0]"))
    (folder / "net-bigint.json").write_text(
        json.dumps(_network()).replace("[10, 0]", "[" + "9" * 5000 + ", 0]"))
    dump("net-narrow.json", _network(vessels=[{"from": "in", "to": "out", "width": 0.001}]))
    dump("net-zero-width.json", _network(vessels=[{"from": "in", "to": "out", "width": 0}]))
    dump("net-neg-width.json", _network(vessels=[{"from": "in", "to": "out", "width": -1}]))
    dump("net-str-width.json", _network(vessels=[{"from": "in", "to": "out", "width": "1"}]))
    dump("net-zero-length.json", _network(nodes={"in": [0, 0], "out": [0, 0]}))
    dump("net-self-loop.json", _network(vessels=[{"from": "in", "to": "in", "width": 1}]))
    dump("net-unknown-node.json", _network(vessels=[{"from": "in", "to": "zz", "width": 1}]))
    dump("net-no-vessels.json", _network(vessels=None))
    dump("net-no-nodes.json", _network(nodes=None))
    dump("net-empty-vessels.json", _network(vessels=[]))
    dump("net-nodes-list.json", _network(nodes=[[0, 0], [10, 0]]))
    dump("net-bad-inlet.json", _network(inlet="nowhere"))
    dump("net-inlet-is-outlet.json", _network(outlets=["in"]))
    dump("net-no-outlets.json", _network(outlets=[]))
    dump("net-version9.json", _network(version=9))
    dump("net-format.json", _network(format="something-else"))
    dump("net-units.json", _network(units="furlongs"))
    dump("net-long-name.json", _network(name="n" * 5000))
    dump("net-goal.json", _network(goal="nowhere"))
    dump("net-start.json", _network(start_regions={"clump": {"center": [50, 50], "size": 0.8}}))
    dump("net-start-nan.json", _network(start_regions={"clump": {"center": [float("nan"), 0],
                                                                  "size": -1}}))
    dump("net-array.json", [])
    dump("net-null.json", None)
    dump("net-string.json", "tree5")
    (folder / "net-deep.json").write_text("[" * 100000 + "]" * 100000)
    (folder / "net-deep-obj.json").write_text('{"a":' * 50000 + "1" + "}" * 50000)
    (folder / "net-garbage.json").write_text("{this is not json")
    (folder / "net-empty.json").write_text("")
    (folder / "net-bom.json").write_bytes(b"\xef\xbb\xbf" + json.dumps(_network()).encode())
    (folder / "net-latin1.json").write_bytes(  # ensure_ascii=False: the byte E9, not \u00e9
        json.dumps(_network(name="caf\u00e9"), ensure_ascii=False).encode("latin-1"))
    (folder / "net-binary.json").write_bytes(bytes(range(256)) * 4)
    (folder / "net-dup-keys.json").write_text(
        json.dumps(_network())[:-1] + ', "inlet": "out"}')


def _images(folder: Path) -> None:
    import numpy as np
    from PIL import Image

    pixels = np.zeros((60, 200), np.uint8)
    pixels[25:35, :] = 255
    Image.fromarray(pixels).save(folder / "vessel.png")
    good = (folder / "vessel.png").read_bytes()
    (folder / "truncated.png").write_bytes(good[: len(good) // 2])
    (folder / "notpng.png").write_text("GIF89a? no: plain text pretending to be a picture\n")
    (folder / "empty.png").write_bytes(b"")
    (folder / "bomb.png").write_bytes(_bomb_png(20000))
    Image.fromarray(np.full((40, 40), np.nan, np.float32)).save(folder / "nan.tif")
    Image.fromarray(np.zeros((1, 1), np.uint8)).save(folder / "tiny.png")
    Image.fromarray(np.zeros((50, 50), np.uint8)).save(folder / "black.png")
    Image.fromarray(np.full((50, 50), 255, np.uint8)).save(folder / "white.png")
    (folder / "existing.png").write_bytes(good)
    (folder / "frames").mkdir()  # a folder of frames: a video swarm track reads without ffmpeg
    for i in range(3):
        frame = np.full((40, 60), 200, np.uint8)
        frame[10:14, 10 + 5 * i:14 + 5 * i] = 20
        Image.fromarray(frame).save(folder / "frames" / f"f{i:03d}.png")
    (folder / "text.mp4").write_text("not a video, whatever its name says\n")


def _drawings(folder: Path) -> None:
    shutil.copy(DATA / "networks" / "y-inkscape.svg", folder / "y.svg")
    shutil.copy(DATA / "networks" / "y-lines.dxf", folder / "y.dxf")
    line = '<line x1="0" y1="5" x2="10" y2="5" stroke="black" stroke-width="1"/>'
    (folder / "bomb.svg").write_text(BILLION_LAUGHS)
    (folder / "xxe.svg").write_text(XXE)
    (folder / "html.svg").write_text(HTML)
    (folder / "empty.svg").write_text("")
    (folder / "notxml.svg").write_text("<<<< this is < not > xml &&&")
    (folder / "nan.svg").write_text(_svg("NaN", "NaN", "0 0 nan nan", line.replace(
        'x2="10"', 'x2="nan"')))
    (folder / "huge.svg").write_text(_svg("1e308mm", "1e308mm", "0 0 1e308 1e308",
                                          line.replace('x2="10"', 'x2="1e308"')))
    (folder / "nolines.svg").write_text(_svg("10mm", "10mm", "0 0 10 10", ""))
    (folder / "deep.svg").write_text('<svg xmlns="http://www.w3.org/2000/svg">'
                                     + "<g>" * 20000 + "</g>" * 20000 + "</svg>")
    (folder / "garbage.dxf").write_text("0\nSECTION\n2\nENTITIES\n0\nLINE\n10\nabc\n")
    (folder / "empty.dxf").write_text("")
    (folder / "binary.dxf").write_bytes(bytes(range(256)) * 8)


def _tables(folder: Path) -> None:
    shutil.copy(DATA / "cfd" / "paraview-line.csv", folder / "cfd.csv")
    text = {
        "script-garbage.csv": "t,gx,gy\nfoo,bar,baz\n\x01\x02\n",
        "script-nan.csv": "0,nan,0\n1,inf,0\n",
        "script-huge.csv": "0,1e308,0\n1,-1e308,0\n",
        "script-backwards.csv": "1,0,0\n0,10,0\n",
        "script-empty.csv": "",
        "chain-garbage.csv": "B_mT,n\nthree,many\n",
        "chain-nan.csv": "3,nan\n",
        "chain-neg.csv": "3,-12000\n",
        "chain-empty.csv": "",
        "exp.csv": "field_mT,gradient_mT_per_m,seconds\n3,1000,5.0\n2,500,9.0\n",
        "exp-garbage.csv": "what,is,this\n1,2\n\x00\n",
        "exp-nan.csv": "field_mT,gradient_mT_per_m,seconds\nnan,nan,nan\ninf,1e308,-1\n",
        "exp-neg.csv": "field_mT,gradient_mT_per_m,seconds\n-3,-1000,-5\n",
        "exp-header.csv": "field_mT,gradient_mT_per_m,seconds\n",
        "exp-empty.csv": "",
        "cfd-garbage.csv": "x,y,u,v\nnot,a,number,here\n",
        "cfd-empty.csv": "",
        "cfd-header.csv": '"U_0","U_1","U_2","Points_0","Points_1","Points_2"\n',
        "cfd-nan.csv": '"U_0","U_1","U_2","Points_0","Points_1","Points_2"\n'
                       + "nan,nan,0,nan,nan,0\n" * 20,
        "cfd-one.csv": '"U_0","U_1","U_2","Points_0","Points_1","Points_2"\n0,0,0,0,0,0\n',
        "existing.csv": "precious,data\n1,2\n",
        "existing.json": '{"precious": true}\n',
        "cfg-wrong-type.toml": 'flow = "fast"\n',
        "cfg-unknown.toml": "nosuchkey = 1\n",
        "cfg-not-toml.toml": "[[[ = this is not toml\n",
        "cfg-nan.toml": "flow = nan\n",
        "cfg-inf.toml": "field = inf\n",
        "cfg-neg.toml": "particles = -5\n",
        "cfg-bigint.toml": "particles = 99999999999999999999999\n",
        "cfg-array.toml": "network = [1, 2]\n",
        "cfg-table.toml": "[flow]\nspeed = 1\n",
        "cfg-bool.toml": "duration = true\n",
        "cfg-network.toml": 'network = "nosuchnetwork"\n',
        "cfg-deep.toml": "a = " + "[" * 3000 + "]" * 3000 + "\n",
        "cfg-empty-key.toml": '"" = 1\n',
    }
    for name, content in text.items():
        (folder / name).write_text(content)
    (folder / "cfd-binary.csv").write_bytes(bytes(range(256)) * 16)
    (folder / "cfg-binary.toml").write_bytes(bytes(range(256)))
    (folder / "fw-garbage.bin").write_bytes(random.Random(7).randbytes(4096))
    (folder / "fw-empty.bin").write_bytes(b"")
    (folder / "existing.npz").write_bytes(b"precious")
    (folder / "existing-dir").mkdir()
    (folder / "existing-dir" / "keep.txt").write_text("keep\n")
    os.mkfifo(folder / "fifo.csv")
    os.mkfifo(folder / "fifo.json")
    os.mkfifo(folder / "fifo.png")


def _flow_fields(folder: Path, swarm: Callable[[list[str], Path], int]) -> None:
    import numpy as np

    code = swarm(["flow", "solve", "--network", "straight", "--flow-model", "poiseuille",
                  "-q", "-o", "flow.npz"], folder)
    assert code == 0 and (folder / "flow.npz").is_file(), "the valid flow field was not made"
    arrays = dict(np.load(folder / "flow.npz", allow_pickle=False))

    def variant(name: str, **changes) -> None:
        data = {**arrays, **changes}
        np.savez_compressed(folder / name, **{k: v for k, v in data.items() if v is not None})

    variant("flow-bad-network.npz", network_text=np.array("{this is not json"))
    variant("flow-narrow-network.npz", network_text=np.array(json.dumps(_network(
        vessels=[{"from": "in", "to": "out", "width": 0.001}]))))
    variant("flow-nan.npz", velocity=np.full_like(arrays["velocity"], np.nan))
    variant("flow-bad-grid.npz", grid=np.array([np.nan, 0, -1, 1e12, 3], np.float64))
    variant("flow-no-velocity.npz", velocity=None)
    variant("flow-version9.npz", version=np.array(9))
    good = (folder / "flow.npz").read_bytes()
    (folder / "flow-truncated.npz").write_bytes(good[: len(good) // 2])
    (folder / "flow-garbage.npz").write_bytes(random.Random(3).randbytes(3000))
    (folder / "flow-empty.npz").write_bytes(b"")
    (folder / "flow-text.npz").write_text("x,y,u,v\n0,0,0,0\n")


def build(folder: Path, swarm: Callable[[list[str], Path], int]) -> list[Case]:
    """Write every fixture into ``folder`` (``swarm(argv, cwd)`` runs a swarm command there
    and returns its exit code: the valid flow field is made by swarm itself) and return the
    cases."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = random.Random(29)
    _broken_logs(folder, (DATA / "golden-v1.h5").read_bytes(), rng)
    _networks(folder)
    _images(folder)
    _drawings(folder)
    _tables(folder)
    shutil.copytree(DATA / "fuzz" / "sweep", folder / "sweep")
    _flow_fields(folder, swarm)
    return cases()


FIXTURES = (
    # the names build writes; materialise and the input checks go by them
    "run.h5 truncated.h5 header-only.h5 zeroed-header.h5 bitflip.h5 random.h5 empty.h5 text.h5 "
    "json.h5 dir.h5 fifo.h5 loop.h5 dangling.h5 plain.h5 bad-network.h5 deep-network.h5 "
    "nan-params.h5 version99.h5 other-format.h5 recording.h5 no-positions.h5 no-frames.h5 "
    "no-attrs.h5 nan-times.h5 inf-gradient.h5 bad-summary.h5 bad-events.h5 backwards-time.h5 "
    "net-ok.json net-nan.json net-inf.json net-nan-width.json net-huge.json net-1e400.json "
    "net-bigint.json net-narrow.json net-zero-width.json net-neg-width.json net-str-width.json "
    "net-zero-length.json net-self-loop.json net-unknown-node.json net-no-vessels.json "
    "net-no-nodes.json net-empty-vessels.json net-nodes-list.json net-bad-inlet.json "
    "net-inlet-is-outlet.json net-no-outlets.json net-version9.json net-format.json "
    "net-units.json net-long-name.json net-goal.json net-start.json net-start-nan.json "
    "net-array.json net-null.json net-string.json net-deep.json net-deep-obj.json "
    "net-garbage.json net-empty.json net-bom.json net-latin1.json net-binary.json "
    "net-dup-keys.json "
    "vessel.png truncated.png notpng.png empty.png bomb.png nan.tif tiny.png black.png "
    "white.png existing.png frames text.mp4 "
    "y.svg y.dxf bomb.svg xxe.svg html.svg empty.svg notxml.svg nan.svg huge.svg nolines.svg "
    "deep.svg garbage.dxf empty.dxf binary.dxf "
    "cfd.csv script-garbage.csv script-nan.csv script-huge.csv script-backwards.csv "
    "script-empty.csv chain-garbage.csv chain-nan.csv chain-neg.csv chain-empty.csv exp.csv "
    "exp-garbage.csv exp-nan.csv exp-neg.csv exp-header.csv exp-empty.csv cfd-garbage.csv "
    "cfd-empty.csv cfd-header.csv cfd-nan.csv cfd-one.csv existing.csv existing.json "
    "cfg-wrong-type.toml cfg-unknown.toml cfg-not-toml.toml cfg-nan.toml cfg-inf.toml "
    "cfg-neg.toml cfg-bigint.toml cfg-array.toml cfg-table.toml cfg-bool.toml "
    "cfg-network.toml cfg-deep.toml cfg-empty-key.toml cfd-binary.csv cfg-binary.toml "
    "fw-garbage.bin fw-empty.bin existing.npz existing-dir fifo.csv fifo.json fifo.png "
    "sweep flow.npz flow-bad-network.npz flow-narrow-network.npz flow-nan.npz "
    "flow-bad-grid.npz flow-no-velocity.npz flow-version9.npz flow-truncated.npz "
    "flow-garbage.npz flow-empty.npz flow-text.npz"
).split()
_FIXTURE_SET = frozenset(FIXTURES)

BROKEN_LOGS = [n for n in FIXTURES if n.endswith(".h5") and n != "run.h5"]
# net-bom.json is a good network with a UTF-8 byte-order mark (Notepad and other Windows tools
# write one): swarm reads it (utf-8-sig), so it is a case that must load, not a bad network
BAD_NETWORKS = [n for n in FIXTURES if n.startswith("net-")
                and n not in ("net-ok.json", "net-bom.json")]
BAD_FLOWS = [n for n in FIXTURES if n.startswith("flow-")]
BAD_CONFIGS = [n for n in FIXTURES if n.startswith("cfg-")]
BAD_SVGS = "bomb.svg xxe.svg html.svg empty.svg notxml.svg nan.svg huge.svg nolines.svg " \
           "deep.svg".split()
BAD_IMAGES = "truncated.png notpng.png empty.png bomb.png nan.tif tiny.png black.png " \
             "white.png".split()
BAD_PATHS = ["nosuch.h5", "", "dir.h5", "fifo.h5", "loop.h5", "dangling.h5", LONG_NAME,
             LONG_PATH]


def inputs_of(argv) -> tuple[str, ...]:
    """The fixtures an argv names: as a whole argument, after KEY= or script:, or as the first
    folder of a path."""
    found: list[str] = []
    for arg in argv:
        for candidate in (arg, arg.split("=", 1)[-1], arg.split(":", 1)[-1],
                          arg.split("/", 1)[0]):
            if candidate in _FIXTURE_SET and candidate not in found:
                found.append(candidate)
    return tuple(found)


def materialise(master: Path, names, folder: Path) -> None:
    """Copies of the named fixtures in ``folder``: FIFOs and links made again, not opened."""
    folder.mkdir(parents=True, exist_ok=True)
    for name in names:
        src, dst = master / name, folder / name
        mode = os.lstat(src).st_mode
        if stat.S_ISLNK(mode):
            os.symlink(os.readlink(src), dst)
        elif stat.S_ISFIFO(mode):
            os.mkfifo(dst)
        elif stat.S_ISDIR(mode):
            shutil.copytree(src, dst, symlinks=True)
        else:
            shutil.copy2(src, dst)


# -- the cases ----------------------------------------------------------------------------

BAD_NUMBERS = ["nan", "inf", "-inf", "1e308", "-1e308", "abc", "", "1e999"]
SHORT_BAD_NUMBERS = ["nan", "-inf", "1e308", "x"]
# the trial parameters: every value of BAD_NUMBERS is outside each one's range
PARAMS = ["field", "gradient-limit", "flow", "particles", "duration", "friction",
          "particle-diameter", "particle-density", "chain-length", "viscosity", "fluid-density",
          "magnetization", "dt", "minor-steps", "grid-spacing", "mesh-size", "seed",
          "floor-friction", "aggregate-diameter", "aggregate-fraction", "field-angle",
          "saturation", "temperature"]
INTEGER_PARAMS = ["particles", "chain-length", "minor-steps", "seed"]
# one parameter of each kind (a float with an open bound, a float with a closed one, an integer
# from 1, an integer from 0): they are read by one parser each, so these get every bad number
PARAM_KINDS = ["field", "dt", "particles", "seed"]
CHEAP = {"--network": "straight", "--flow-model": "zero", "--duration": "0.1",
         "--particles": "4"}


def _with(base: list[str], cheap: dict[str, str | None], *args: str) -> tuple[str, ...]:
    """base + the cheap companions that args do not set (None: a flag) + args."""
    given = {a.split("=", 1)[0] for a in args if a.startswith("--")}
    if "--flow-field" in given:  # the field is the flow, and holds its network
        given |= {"--flow-model", "--network"}
    extra = [x for k, v in cheap.items() if k not in given
             for x in ((k,) if v is None else (k, v))]
    return (*base, *extra, *args)


def _steer(*args: str) -> tuple[str, ...]:
    return _with(["steer", "--headless", "--no-log"], CHEAP, *args)


def _steer_logged(*args: str) -> tuple[str, ...]:
    return _with(["steer", "--headless"], CHEAP, *args)


SWEEP_CHEAP = {**CHEAP, "--trials": "1", "--workers": "1", "--no-logs": None, "--out": "sw"}


def _sweep(*args: str) -> tuple[str, ...]:
    return _with(["sweep"], SWEEP_CHEAP, *args)


SENS_CHEAP = {"--at": "flow=0.005", "--assumption": "friction", "--trials": "1",
              "--workers": "1", "--out": "se", "--network": "straight", "--flow-model": "zero",
              "--duration": "0.1", "--particles": "4"}


def _sensitivity(*args: str) -> tuple[str, ...]:
    return _with(["sensitivity"], SENS_CHEAP, *args)


VALIDATE_CHEAP = {"--fields": "3", "--gradients": "1000", "--particles": "4",
                  "--duration": "2"}


def _validate(*args: str) -> tuple[str, ...]:
    return _with(["validate"], VALIDATE_CHEAP, *args)


WARMUP_CHEAP = {"--network": "straight", "--flow-model": "zero", "--backend": "cpu"}


def _warmup(*args: str) -> tuple[str, ...]:
    return _with(["warmup"], WARMUP_CHEAP, *args)


FLOW_CHEAP = {"--network": "straight", "--flow-model": "poiseuille"}


def _flow(sub: str, *args: str) -> tuple[str, ...]:
    return _with(["flow", sub], FLOW_CHEAP, *args)


def issue_cases() -> list[Case]:
    """The 40 invocations issue 29 lists (its item 2), as near as its words give them."""
    c = Case
    return [
        # crashes after the right message (SIGSEGV, SIGABRT at exit: see the subprocess runs)
        c(("steer", "--headless", "--no-log", "--goal", "nosuchoutlet"), note="issue 29"),
        c(("steer", "--headless", "--no-log", "--goal", ""), note="issue 29"),
        c(("steer", "--headless", "--no-log", "--goal", "in"), note="issue 29"),
        c(("steer", "--headless", "--no-log", "--start", ""), note="issue 29"),
        c(("steer", "--headless", "--no-log", "--flow-field", "flow-bad-network.npz"),
          note="issue 29"),
        c(("steer", "--headless", "--no-log", "--network", "net-narrow.json"),
          note="issue 29"),
        # tracebacks
        c(_steer_logged("--log", LONG_NAME + ".h5"), note="issue 29: ENAMETOOLONG"),
        c(("export", "run.h5", "--video", LONG_NAME + ".gif"), note="issue 29: ENAMETOOLONG"),
        c(_sweep("--out", LONG_NAME), note="issue 29: ENAMETOOLONG"),
        c(_steer_logged("--participant", SURROGATES, "--log", "p.h5"),
          note="issue 29: surrogates"),
        c(_steer("--network", "n" * 5000), note="issue 29: 5000-character name"),
        c(("network", "from-image", "bomb.png", "-o", "net.json", "--scale", "10"),
          note="issue 29: decompression bomb"),
        c(("network", "from-image", "nan.tif", "-o", "net.json", "--scale", "10"),
          note="issue 29: TIFF of NaNs"),
        c(("network", "from-svg", "html.svg", "-o", "net.json"), note="issue 29: HTML as SVG"),
        # hangs
        c(("info", "fifo.h5"), note="issue 29: FIFO"),
        c(("network", "from-image", "vessel.png", "-o", "net.json", "--scale", "1e-300"),
          note="issue 29"),
        c(_validate("--gradients", "1:1000:1e-9"), note="issue 29: a trillion points"),
        c(_sensitivity("--morris", "100000000"), note="issue 29"),
        # outputs over their own inputs
        c(("report", "run.h5", "-o", "r.png", "--table", "csv", "--table-out", "run.h5"),
          note="issue 29: output = input"),
        c(("report", "sweep", "-o", "r.png", "--table", "csv", "--table-out",
           "sweep/summary.csv"), note="issue 29: output = input"),
        c(_validate("--experiment", "exp.csv", "--table", "exp.csv"),
          note="issue 29: output = input"),
        c(("network", "from-image", "vessel.png", "-o", "vessel.png", "--scale", "10",
           "--force"), note="issue 29: output = input"),
        c(("network", "from-svg", "y.svg", "-o", "y.svg", "--force"),
          note="issue 29: output = input"),
        # existing outputs replaced without --force
        c(("report", "run.h5", "-o", "existing.png"), note="issue 29: existing output"),
        c(("report", "run.h5", "-o", "r.png", "--table", "csv", "--table-out",
           "existing.csv"), note="issue 29: existing output"),
        c(("network", "show", "net-ok.json", "--plot", "existing.png"),
          note="issue 29: existing output"),
        c(_flow("show", "--plot", "existing.png"), note="issue 29: existing output"),
        c(_validate("--plot", "existing.png"), note="issue 29: existing output"),
        c(_validate("--table", "existing.csv"), note="issue 29: existing output"),
        # nonsense accepted, or the wrong code
        c(_steer("--log-sample", "-1"), note="issue 29"),
        c(_steer("--log-sample", "0"), note="issue 29"),
        c(_steer("--log-threshold", "-1"), note="issue 29"),
        c(("steer", "--input", "keyboard", "--no-log"), note="issue 29: no terminal"),
        c(_warmup("--network", "nosuchnetwork"), note="issue 29: lines before the error"),
        c(_warmup("--flow-field", "flow-garbage.npz"), note="issue 29: lines before the error"),
        c(_sweep("--scheduler", "tcp://127.0.0.1:1"), codes=frozenset({FAIL, BAD}),
          note="issue 29: no scheduler"),
        c(("network", "from-image", "vessel.png", "-o", "net.json", "--scale", "1e308"),
          note="issue 29: RuntimeWarning"),
        # overwrites its input: refused, --force or not
        c(("network", "from-dxf", "y.dxf", "-o", "y.dxf", "--force"),
          note="output = input"),
        c(("flow", "import", "cfd.csv", "--network", "straight", "-o", "cfd.csv", "--force"),
          note="output = input"),
        c(("network", "show", "net-ok.json", "--plot", "net-ok.json"), note="output = input"),
    ]


def _cases_steer() -> list[Case]:
    out: list[Case] = []
    for key in PARAMS:  # every bad number for one parameter of each kind, two for the others
        values = BAD_NUMBERS if key in PARAM_KINDS else ["nan", "1e308"]
        values = values + (["1.5"] if key in INTEGER_PARAMS else [])
        out += [Case(_steer(f"--{key}", v)) for v in values]
    # --max-force 0 is allowed (0 to 9 N: the Falcon renders no force), so not a case here
    out += [Case(_steer(f"--{key}={v}")) for key in ("max-force", "trials")
            for v in ("nan", "-1", "0", "1e308") if (key, v) != ("max-force", "0")]
    out += [Case(_steer("--log-sample", v)) for v in ("nan", "1e308", "-5")]
    for value in ["", "nosuch", "constant:", "constant:nan,0", "constant:1e308,0",
                  "constant:a,b", "constant:1,2,3", "script:nosuch.csv", "script:",
                  "script:script-garbage.csv", "script:script-nan.csv",
                  "script:script-huge.csv", "script:script-empty.csv",
                  "script:script-backwards.csv", "script:fifo.csv", "script:existing-dir",
                  "autopilot:nosuch", "autopilot:operator:reaction=nan",
                  "autopilot:operator:nosuch=1", "operator:", *SHELL[:3]]:
        out.append(Case(_steer("--input", value)))
    out.append(Case(_steer("--input", "falcon"), codes=frozenset({BAD, DEVICE})))
    nets = ["", "nosuch", "nosuch.json", "existing-dir", "fifo.json", LONG_NAME + ".json",
            *BAD_NETWORKS, *SHELL, *UNICODE]
    out += [Case(_steer("--network", n)) for n in nets]
    for opt in ("--goal", "--start"):
        out += [Case(_steer(opt, v)) for v in ("nosuch", "in", "", ";rm -rf ~", "\udcff")]
    for opt in ("--flow-model", "--drag-diameter", "--mobility", "--magnetization-law",
                "--haptics", "--backend"):
        out += [Case(_steer(opt, v)) for v in ("nosuch", "", "\u2603")]
    out += [Case(_steer("--pulse", v)) for v in ("", "1", "nan:0.5", "1:nan", "1e308:0.5",
                                                 "a:b", "-1:0.5", "1:2", "1:0.5:3")]
    out += [Case(_steer("--chain-table", t)) for t in ("nosuch.csv", "chain-garbage.csv",
                                                       "chain-nan.csv", "chain-neg.csv",
                                                       "chain-empty.csv", "existing-dir",
                                                       "fifo.csv")]
    out += [Case(_steer("--flow-field", f)) for f in (*BAD_FLOWS[1:], "nosuch.npz",
                                                      "existing-dir", "fifo.csv", "run.h5")]
    # the config's network is refused only where no --network overrides it
    out.append(Case(("steer", "--headless", "--no-log", "--flow-model", "zero", "--duration",
                     "0.1", "--particles", "4", "--config", "cfg-network.toml")))
    out += [Case(_steer("--config", f)) for f in (*(c for c in BAD_CONFIGS
                                                   if c != "cfg-network.toml"), "nosuch.toml",
                                                  "existing-dir", "fifo.csv")]
    out += [Case(_steer_logged("--log", p)) for p in
            ("dir.h5", "nodir/x.h5", LONG_PATH, "fifo.h5", "loop.h5", "", "run.h5",
             "existing.csv", "flow.npz")]
    out.append(Case(("steer", "--headless", "--log", "x.h5", "--no-log", "--network",
                     "straight", "--duration", "nan")))
    out += [Case(("steer", *a)) for a in (("--nosuch",), ("extra",), ("--headless", "--dt"),
                                          ("--brownian", "--no-brownian", "--temperature",
                                           "-1", "--headless", "--no-log"))]
    # live (no --headless): refused before any view opens
    out += [Case(("steer", "--no-log", "--input", "none", f"--{k}", "nan"))
            for k in ("field", "flow", "duration")]
    return out


def _cases_logs() -> list[Case]:
    out: list[Case] = []
    any_bad = frozenset({FAIL, BAD})
    for log in [*BROKEN_LOGS, "nosuch.h5", LONG_NAME, LONG_PATH, ""]:
        out.append(Case(("info", log), codes=any_bad | {OK}))
        out.append(Case(("check", log), codes=any_bad))
        out.append(Case(("recover", log, "-o", "fixed.h5"), codes=any_bad | {OK}))
        out.append(Case(("export", log, "-o", "out"), codes=any_bad | {OK}))
        out.append(Case(("replay", log), codes=any_bad | {OK}))
    out += [Case(("info", "--json", log), codes=any_bad | {OK}) for log in BROKEN_LOGS[:8]]
    for target in ("run.h5", "nodir/x.h5", LONG_NAME, "dir.h5", "plain.h5", "existing.csv",
                   "fifo.h5", ""):
        out.append(Case(("recover", "run.h5", "-o", target)))
    for args in (("--format", "nosuch"), ("--format", ""), ("--every", "0"), ("--every", "-1"),
                 ("--every", "nan"), ("--every", "1e308"), ("-o", "run.h5"),
                 ("-o", "run.h5", "--force"), ("-o", "existing-dir"), ("-o", "existing.csv"),
                 ("-o", LONG_PATH), ("--format", "npz", "-o", "plain.h5", "--force"),
                 ("--video", "run.h5"), ("--video", "x.txt"), ("--video", "nodir/x.gif"),
                 ("--video", "existing.png"), ("--video", "fifo.png"),
                 ("--video", "v.gif", "--fps", "nan"), ("--video", "v.gif", "--fps", "0"),
                 ("--video", "v.gif", "--fps", "-1"), ("--video", "v.gif", "--fps", "1e308"),
                 ("--video", "v.gif", "--width", "0"), ("--video", "v.gif", "--width", "-5"),
                 ("--video", "v.gif", "--width", "1000000000"),
                 ("--video", "v.gif", "--width", "nan")):
        out.append(Case(("export", "run.h5", *args)))
    for args in (("--speed", "nan"), ("--speed", "0"), ("--speed", "-1"), ("--speed", "inf"),
                 ("--speed", "1e308"), ("--start-at", "nan"), ("--start-at", "-1"),
                 ("--start-at", "1e308"), ("--until", "nan"), ("--until", "-1"),
                 ("--start-at", "1.5", "--until", "0.5"), ("--verify", "--flow-field",
                                                           "flow-garbage.npz"),
                 ("--verify", "--flow-field", "nosuch.npz"),
                 ("--verify", "--flow-field", "fifo.csv"), ("--nosuch",)):
        out.append(Case(("replay", "run.h5", *args)))
    out += [Case((cmd,)) for cmd in ("info", "check", "recover", "export", "replay")]
    return out


def _cases_studies() -> list[Case]:
    out: list[Case] = []
    for key in PARAM_KINDS:  # the sweep reads its parameters as steer does: one of each kind
        out += [Case(_sweep(f"--{key}", v)) for v in SHORT_BAD_NUMBERS]
    for vary in ("", "flow", "flow=", "=1", "nosuch=1", "flow=a,b", "flow=1:0:1",
                 "flow=0:1:0", "flow=0.001:0.01:1e-12", "flow=nan", "flow=1e308",
                 "flow=0.001,,0.002", "seed=1:1000000000:1", "controller=nosuch",
                 "start=nosuch", "flow=0.001;rm -rf ~"):
        out.append(Case(_sweep("--vary", vary)))
    for args in (("--preset", "nosuch"), ("--preset", ""), ("--trials", "0"),
                 ("--trials", "-1"), ("--controller", "nosuch"), ("--controller", ""),
                 ("--controller", "operator:reaction=nan"), ("--participants", "0"),
                 ("--seed", "-1"), ("--out", "run.h5"), ("--out", "existing.csv"),
                 ("--out", "fifo.csv"), ("--out", LONG_PATH), ("--out", ""),
                 ("--out", "sweep", "--vary", "flow=0.003"),
                 ("--log-every", "0"), ("--log-every", "-1"), ("--log-sample", "-1"),
                 ("--log-threshold", "-1"), ("--workers", "0"), ("--workers", "-1"),
                 ("--workers", "nan"), ("--scheduler", "nonsense"), ("--scheduler", ""),
                 ("--dask", "nosuch"), ("--network", "net-garbage.json"),
                 ("--network", "nosuch"), ("--goal", "nosuch"), ("--start", "nosuch"),
                 ("--flow-field", "flow-garbage.npz"), ("--config", "cfg-wrong-type.toml"),
                 ("--backend", "nosuch"), ("--pulse", "nan:1"), ("extra",)):
        out.append(Case(_sweep(*args)))
    for args in (("--at", "nosuch"), ("--at", ""), ("--at", "flow=nan"),
                 ("--at", "nosuch=1"), ("--at", "flow=1e308"), ("--assumption", "nosuch"),
                 ("--assumption", ""), ("--assumption", ",,"),  # --morris 0 is the default: none

                 ("--morris", "-1"), ("--morris", "nan"), ("--levels", "3"),
                 ("--levels", "0"), ("--levels", "1000000001"), ("--trials", "0"),
                 ("--seed", "-1"), ("--controller", "nosuch"), ("--out", "run.h5"),
                 ("--out", LONG_NAME), ("--workers", "0"), ("--dask", "nosuch"),
                 ("--network", "net-deep.json"), ("--particles", "nan"),
                 ("--duration", "-1"), ("--config", "cfg-not-toml.toml"),
                 ("--flow-model", "nosuch"), ("--mobility", "nosuch")):
        out.append(Case(_sensitivity(*args)))
    return out


def _cases_analysis() -> list[Case]:
    out: list[Case] = []
    for args in (("--kind", "nosuch"), ("--kind", ""), ("--x", "nosuch"),
                 ("--group", "nosuch"), ("--by", "nosuch"), ("--paper", "nosuch"),
                 ("--paper", "fig9"), ("--table", "nosuch"), ("--table", "xml"),
                 ("--kind", "sensitivity")):
        out.append(Case(("report", "run.h5", "-o", "r.png", *args)))
    # the golden log's two trials are participant P01's: a learning curve of one person is
    # a figure that can be drawn (it is not a bad input)
    for args in (("--kind", "learning"), ("--by", "participant")):
        out.append(Case(("report", "run.h5", "-o", "r.png", *args), codes=frozenset({0})))
    for args in (("-o", "r.txt"), ("-o", "r"), ("-o", "nodir/r.png"),
                 ("-o", LONG_NAME + ".png"), ("-o", "run.h5"), ("-o", "existing-dir"),
                 ("-o", "fifo.png"), ("-o", "r.png", "--table", "csv", "--table-out",
                                      "existing-dir"),
                 ("-o", "r.png", "--table", "json", "--table-out", "run.h5"),
                 ("-o", "r.png", "--table", "csv", "--table-out", "r.png")):
        out.append(Case(("report", "run.h5", *args)))
    for paths in (("nosuch.h5",), ("run.h5", "sweep"), ("truncated.h5",), ("empty.h5",),
                  ("dir.h5",), ("fifo.h5",), ("text.h5",), ("plain.h5",), ("sweep/summary.csv",),
                  ("existing-dir",), ("run.h5", "run.h5", "loop.h5")):
        out.append(Case(("report", *paths, "-o", "r.png"), codes=frozenset({FAIL, BAD})))
    out.append(Case(("report", "sweep", "-o", "sweep/summary.json")))
    out.append(Case(("report", "sweep", "-o", "r.png", "--x", "nosuch")))
    out.append(Case(("report", "-o", "r.png")))
    for opt in ("--fields", "--gradients"):
        for v in ("", "a", "1:0:1", "1:1000:0", "1:1000:-1", "nan", "-100", "0", "1e308",
                  "1,,2", "1:1000", "inf:1000:1"):
            out.append(Case(_validate(opt, v)))
    for args in (("--distance", "nan"), ("--distance", "0"), ("--distance", "-1"),
                 ("--distance", "inf"), ("--distance", "1e308"),
                 ("--experiment", "nosuch.csv"), ("--experiment", "exp-garbage.csv"),
                 ("--experiment", "exp-nan.csv"), ("--experiment", "exp-neg.csv"),
                 ("--experiment", "exp-header.csv"), ("--experiment", "exp-empty.csv"),
                 ("--experiment", "existing-dir"), ("--experiment", "fifo.csv"),
                 ("--fit", "nosuch"), ("--fit", "viscosity"),
                 ("--experiment", "exp.csv", "--plot", "exp.csv"), ("--plot", "p.txt"),
                 ("--plot", "nodir/p.png"), ("--table", "existing-dir"),
                 ("--table", LONG_NAME + ".csv"), ("--chain-table", "chain-garbage.csv"),
                 ("--particles", "0"), ("--seed", "-1"), ("--duration", "nan"),
                 ("--mobility", "nosuch"), ("--pulse", "x"), ("--dims", "4"),
                 ("--dims", "x"), ("--dims", "3", "--floor-friction", "0.5"),
                 ("--dims", "3", "--friction", "nan"), ("--friction", "-1")):
        out.append(Case(_validate(*args)))
    for key in PARAMS:
        if key not in ("flow", "field", "gradient-limit", "friction", "fluid-density",
                       "mesh-size", "particles", "duration", "seed"):
            out += [Case(_validate(f"--{key}", v)) for v in ("nan",)]
    return out


def _cases_warmup_flow() -> list[Case]:
    out: list[Case] = []
    for args in (("--preset", "nosuch"), ("--vary", "flow=nan"), ("--vary", "nosuch=1"),
                 ("--vary", "flow=1:0:1"), ("--backend", "nosuch"), ("--backend", ""),
                 ("--network", "net-garbage.json"), ("--network", "net-deep.json"),
                 ("--network", "fifo.json"), ("--flow-field", "flow-bad-network.npz"),
                 ("--flow-field", "nosuch.npz"), ("--flow-field", "flow-truncated.npz"),
                 ("--config", "cfg-nan.toml"), ("--config", "cfg-binary.toml"),
                 ("--goal", "nosuch"), ("--start", "nosuch"), ("--mobility", "nosuch"),
                 ("--flow", "nan"), ("--mesh-size", "0"), ("--grid-spacing", "1e-300"),
                 ("--dt", "nan"), ("--pulse", "1:nan")):
        out.append(Case(_warmup(*args)))
    for sub in ("solve", "show"):
        for args in (("--network", "nosuch"), ("--network", "net-garbage.json"),
                     ("--network", "net-narrow.json"), ("--network", "net-1e400.json"),
                     ("--flow", "nan"), ("--flow", "-1"), ("--flow", "1e308"),
                     ("--flow-model", "nosuch"), ("--mesh-size", "0"), ("--mesh-size", "nan"),
                     ("--grid-spacing", "0"), ("--grid-spacing", "1e-300"),
                     ("--config", "cfg-wrong-type.toml"), ("--config", "fifo.csv")):
            out.append(Case(_flow(sub, *args)))
    for args in (("-o", "nodir/f.npz"), ("-o", LONG_NAME + ".npz"), ("-o", "existing-dir"),
                 ("-o", "existing.npz"), ("-o", "run.h5", "--force"), ("-o", "f.txt"),
                 ("-o", "fifo.csv")):
        out.append(Case(_flow("solve", *args)))
    for args in (("--flow-field", "flow-bad-network.npz"), ("--flow-field", "flow-nan.npz"),
                 ("--flow-field", "flow-bad-grid.npz"), ("--flow-field", "flow-no-velocity.npz"),
                 ("--flow-field", "flow-version9.npz"), ("--flow-field", "flow-truncated.npz"),
                 ("--flow-field", "flow-garbage.npz"), ("--flow-field", "flow-empty.npz"),
                 ("--flow-field", "flow-text.npz"), ("--flow-field", "existing-dir"),
                 ("--flow-field", "fifo.csv"), ("--plot", "p.txt"), ("--plot", "nodir/p.png"),
                 ("--plot", "flow.npz", "--flow-field", "flow.npz"),
                 ("--flow-field", "flow-narrow-network.npz")):
        out.append(Case(("flow", "show", *args)))
    for table in ("cfd-garbage.csv", "cfd-empty.csv", "cfd-header.csv", "cfd-nan.csv",
                  "cfd-one.csv", "cfd-binary.csv", "nosuch.csv", "existing-dir", "fifo.csv"):
        out.append(Case(("flow", "import", table, "--network", "straight", "-o", "f.npz")))
    for args in (("--length-unit", "furlong"), ("--velocity-unit", "c"),
                 ("--solution", "nosuch"), ("--solution", "-1"), ("--plane", "z="),
                 ("--plane", "z=nan"), ("--plane", "q=1"), ("--plane-tolerance", "nan"),
                 ("--plane-tolerance", "-1"), ("--grid-spacing", "nan"),
                 ("--network", "net-garbage.json"), ("--network", "nosuch")):
        out.append(Case(("flow", "import", "cfd.csv", "--network", "straight", "-o", "f.npz",
                         *args)))
    out.append(Case(("flow", "import", "cfd.csv", "--network", "straight", "-o",
                     "existing.npz")))
    for args in (("-o", "f.txt"), ("-o", "run.h5"), ("-o", "run.h5", "--force"),
                 ("-o", "flow.npz", "--flow-field", "flow.npz", "--force"),
                 ("-o", "f.csv", "--stride", "0"), ("-o", "f.csv", "--stride", "-1"),
                 ("-o", "f.csv", "--format", "nosuch"), ("-o", "f.csv", "--flow-field",
                                                         "flow-garbage.npz"),
                 ("-o", "existing.csv"), ("-o", "nodir/f.csv"), ("-o", LONG_NAME + ".csv"),
                 ("-o", "f.csv", "--network", "net-nan.json")):
        out.append(Case(_flow("export", *args)))
    out += [Case(("flow", "clear-cache", "extra")), Case(("flow", "nosuch")),
            Case(("flow", "export"))]
    return out


def _cases_network() -> list[Case]:
    out: list[Case] = []
    for net in ["nosuch", "", "existing-dir", "fifo.json", *BAD_NETWORKS, ";rm -rf ~",
                LONG_NAME]:
        out.append(Case(("network", "show", net)))
        out.append(Case(("network", "check", net), codes=frozenset({FAIL, BAD})))
    for args in (("--plot", "p.txt"), ("--plot", "nodir/p.png"), ("--plot", LONG_NAME + ".png"),
                 ("--plot", "existing-dir"), ("--plot", "fifo.png")):
        out.append(Case(("network", "show", "net-ok.json", *args)))
    # a byte-order mark is read past (utf-8-sig): the network is good
    out += [Case(("network", sub, "net-bom.json"), codes=frozenset({OK})) for sub in ("show",
                                                                                      "check")]
    out += [Case(("network", "check", "net-ok.json", "--grid-spacing", v))
            for v in ("nan", "0", "-1", "1e308", "inf", "x")]
    image = ("network", "from-image", "vessel.png", "-o", "net.json", "--scale", "10")
    for img in (*BAD_IMAGES, "nosuch.png", "existing-dir", "fifo.png", "run.h5"):
        out.append(Case(("network", "from-image", img, "-o", "net.json", "--scale", "10")))
    for args in (("--scale", "nan"), ("--scale", "0"), ("--scale", "-1"), ("--scale", "inf"),
                 ("--width-mm", "nan"), ("--width-mm", "0"), ("--width-mm", "1e-300"),
                 ("--width-mm", "1e308"), ("--threshold", "nan"), ("--threshold", "-1"),
                 ("--threshold", "256"), ("--min-branch", "nan"), ("--min-branch", "-1"),
                 ("--tolerance", "nan"), ("--tolerance", "-1"), ("--width-tolerance", "nan"),
                 ("--width-tolerance", "-1"), ("--inlet", "a,b"), ("--inlet", "nan,0"),
                 ("--inlet", "1"), ("--inlet", ""), ("--outlets", "1,2;x"),
                 ("--outlets", ";;"), ("--outlets", "nan,nan"), ("--plot", "p.txt"),
                 ("--plot", "vessel.png", "--force"), ("-o", "net.txt"), ("-o", "nodir/n.json"),
                 ("-o", LONG_NAME + ".json"), ("-o", "existing-dir"), ("-o", "net-ok.json"),
                 ("-o", "fifo.json")):
        out.append(Case((*image, *args)))
    out.append(Case(("network", "from-image", "vessel.png", "-o", "net.json")))
    out.append(Case(("network", "from-image", "vessel.png", "-o", "net.json", "--scale", "10",
                     "--width-mm", "5")))
    for drawing in (*BAD_SVGS, "nosuch.svg", "existing-dir", "fifo.png", "vessel.png"):
        out.append(Case(("network", "from-svg", drawing, "-o", "net.json")))
    svg = ("network", "from-svg", "y.svg", "-o", "net.json")
    for args in (("--units", "furlong"), ("--units", ""), ("--tolerance", "nan"),
                 ("--tolerance", "0"), ("--tolerance", "-1"), ("--pixel-um", "nan"),
                 ("--pixel-um", "0"), ("--pixel-um", "-1"), ("--width-tolerance", "nan"),
                 ("--inlet", "x,y"), ("--outlets", "nan,1"), ("--name", ""),
                 ("--plot", "y.svg", "--force"), ("-o", "net-ok.json"),
                 ("-o", "nodir/n.json"), ("-o", "y.svg")):
        out.append(Case((*svg, *args)))
    for drawing in ("garbage.dxf", "empty.dxf", "binary.dxf", "nosuch.dxf", "existing-dir",
                    "fifo.csv", "y.svg"):
        out.append(Case(("network", "from-dxf", drawing, "-o", "net.json")))
    dxf = ("network", "from-dxf", "y.dxf", "-o", "net.json")
    for args in (("--width", "nan"), ("--width", "0"), ("--width", "-1"),
                 ("--width", "1e308"), ("--layer", "nosuch"), ("--units", "furlong"),
                 ("--tolerance", "nan"), ("--pixel-um", "0"), ("--inlet", "1"),
                 ("-o", "y.dxf"), ("--plot", "y.dxf", "--force")):
        out.append(Case((*dxf, *args)))
    out += [Case(("network", "nosuch")), Case(("network", "show")),
            Case(("network", "from-image"))]
    return out


def _cases_network_3d() -> list[Case]:
    """swarm network from-swc / from-csv's bad input: what is not a centre-line file, units,
    the output onto its input."""
    out = [Case(("network", "from-swc", f, "-o", "n3.json"))
           for f in ("text.mp4", "nosuch.swc", "existing-dir", "fifo.csv", "run.h5", "y.svg",
                     "")]
    out += [Case(("network", "from-swc", "text.mp4", "-o", "n3.json", "--units", u))
            for u in ("furlong", "", "UM")]
    out += [Case(("network", "from-swc", "y.svg", "-o", o, "--force")) for o in ("y.svg",
                                                                                 "n3.txt")]
    out += [Case(("network", "from-csv", n, "--edges", e, "--inlet", "0", "-o", "n3.json"))
            for n, e in (("text.mp4", "text.mp4"), ("nosuch.csv", "text.mp4"),
                         ("fifo.csv", "text.mp4"), ("text.mp4", "fifo.csv"),
                         ("existing-dir", "text.mp4"))]
    out += [Case(("network", "from-csv", "text.mp4", "--edges", "text.mp4", "--inlet", "0",
                  "-o", "text.mp4", "--force"))]
    out += [Case(("network", "from-vtp", f, "-o", "n3.json"))
            for f in ("text.mp4", "nosuch.vtp", "existing-dir", "fifo.csv", "y.svg", "")]
    out += [Case(("network", "from-vtp", "text.mp4", "-o", "n3.json", *a))
            for a in (("--inlet", "x"), ("--inlet", "1,2"), ("--units", "furlong"))]
    return out


def _cases_track() -> list[Case]:
    """swarm track's bad input: each refused before a frame is decoded (the scale's absence
    once the frames are opened, a text file as video by ffprobe), so no real video is needed."""
    scaled = ("--mm-per-px", "0.01", "--fps", "10")
    out = [Case(("track", video, "-o", "t.h5", *scaled))
           for video in ("text.mp4", "nosuch.mp4", "existing-dir", "fifo.csv", "")]
    for args in (("--mm-per-px", "0", "--fps", "10"), ("--mm-per-px", "nan", "--fps", "10"),
                 (*scaled, "--start", "2", "--end", "1"), (*scaled, "--roi", "0,0,500,500"),
                 (*scaled, "--roi", "5,5,1,1"), ("--fps", "10"),
                 ("--mm-per-px", "0.01"), (*scaled, "--fps", "0")):
        out.append(Case(("track", "frames", "-o", "t.h5", *args)))
    out += [Case(("track", "frames", "-o", o, *scaled)) for o in ("run.h5", "existing-dir",
                                                                 "frames")]
    return out


def _cases_compare() -> list[Case]:
    """swarm compare's bad input: two sessions, what is not a log, the figure onto an input."""
    out = [Case(("compare", "run.h5", other)) for other in (
        "run.h5", "nosuch.h5", "text.mp4", "fifo.csv", "existing-dir", "", *BROKEN_LOGS[:2])]
    out += [Case(("compare", "run.h5", "run.h5", *a)) for a in (
        ("-o", "run.h5"), ("-o", "run.h5", "--force"), ("--trial", "0"), ("--trial", "x"))]
    return out


def _cases_rig() -> list[Case]:
    """swarm rig's bad input: what is not a calibration, and requests out of the allowed."""
    out = [Case(("rig", command, cal)) for command in ("show", "check")
           for cal in ("text.mp4", "nosuch.txt", "existing-dir", "fifo.csv", "run.h5", "",
                       "cfg-not-toml.toml", "cfg-unknown.toml", "y.svg")]
    field = ("rig", "field", "minimag-maps")
    for args in (("--currents", "1,2"), ("--currents", "nan,0,0,0,0,0,0,0"),
                 ("--currents", "1e308,0,0,0,0,0,0,0"), ("--currents", ""),
                 ("--currents", "1,1,1,1,1,1,1,1", "--at", "nan,0,0"),
                 ("--currents", "1,1,1,1,1,1,1,1", "--at", "6,0,0"),
                 ("--currents", "1,1,1,1,1,1,1,1", "--at", ";;"),
                 ("--currents", "1,1,1,1,1,1,1,1", "--at", "1e308,0,0")):
        out.append(Case((*field, *args)))
    paper = ("--field", "3,0,0", "--gradient", "1000,0,0,0,0")
    for cal, args in (("minimag-maps", ("--field", "3,0,0", "--gradient", "1,2")),
                      ("minimag-maps", ("--field", "x", "--gradient", "1,0,0,0,0")),
                      ("minimag-maps", (*paper, "--max-current", "0")),
                      ("minimag-maps", (*paper, "--max-current", "nan")),
                      ("minimag-maps", (*paper, "--max-current", "-1")),
                      ("minimag-maps", (*paper, "--at", "0,0,9")),
                      ("minimag-mpem", (*paper, "--at", "0,0,9")),
                      ("minimag-maps", ("--field", "1e308,0,0", "--gradient", "0,0,0,0,0")),
                      ("ideal", paper)):
        out.append(Case(("rig", "currents", cal, *args)))
    out += [Case(("rig", "show", "minimag-maps", "--max-current", v)) for v in ("0", "nan")]
    out += [Case(("rig", command, name)) for command in ("show", "check")
            for name in (LONG_NAME, LONG_PATH)]
    out += [Case(("rig", "show", "minimag-maps", "--z", z, "--plot", "p.png"))
            for z in ("nan", "6", "-1e308")]
    out += [Case(("rig", "show", "ideal", "--plot", "p.png")),
            Case(("rig", "show", "minimag-maps", "--plot", "run.h5", "--force"))]
    # swarm rig ping: bad actuator specs, coils, seconds and currents (a value wrongly
    # accepted pings the null actuator for a tenth of a second)
    ping = ("rig", "ping", "--seconds", "0.1")
    for spec in ("nosuch", "", "tcp", "tcp:localhost", "tcp::5555", "tcp:localhost:0",
                 "tcp:localhost:99999", "tcp:localhost:x", "tcp:localhost:5555?timeout=nan",
                 "tcp:localhost:5555?timeout=0", "tcp:localhost:5555?bogus=1", "null:x",
                 "log:", "log:run.h5", "log:existing-dir", "log:fifo.csv", "log:nosuch/x.jsonl",
                 f"log:{LONG_NAME}", SHELL[0], UNICODE[1], SURROGATES):
        out.append(Case((*ping, "--actuator", spec, "--coils", "2")))
    null = (*ping, "--actuator", "null")
    out += [Case((*null, "--coils", v)) for v in ("0", "-1", "65", "x", "1e9", "")]
    out += [Case(("rig", "ping", "--actuator", "null", "--coils", "2", "--seconds", v))
            for v in ("nan", "-1", "0", "inf", "1e308", "x")]
    out += [Case((*null, "--coils", "3", "--currents", v))
            for v in ("1,2", "nan,0,0", "1e308,0,0", "", "x,y,z", "1,2,3,4", "2000,0,0")]
    out += [Case(("rig", "ping", "--coils", "2")), Case(("rig", "ping", "--actuator", "null")),
            Case((*ping, "--actuator", "tcp:127.0.0.1:1", "--coils", "2"),
                 frozenset({DEVICE}), "no rig listens: connection refused")]
    return out


def _cases_device_root() -> list[Case]:
    dev = frozenset({BAD, DEVICE})
    out = [Case(("device", "probe", "--seconds", v)) for v in ("nan", "-1", "1e308", "inf",
                                                               "x")]
    out += [Case(("device", "probe", *a), codes=dev) for a in (
        ("--haptics", "nosuch"), ("--max-force", "nan"), ("--max-force", "-1"),
        ("--max-force", "100"), ("--falcon", ""), ("--falcon", "-1"),
        ("--firmware", "fw-garbage.bin"), ("--firmware", "nosuch.bin"))]
    for fw in ("fw-garbage.bin", "fw-empty.bin", "nosuch.bin", "existing-dir", "fifo.csv",
               LONG_NAME):
        out.append(Case(("device", "firmware", fw, "--check")))
        out.append(Case(("device", "firmware", fw), codes=dev))
    out += [Case(("device", "list", "extra")), Case(("device", "nosuch")),
            Case(("device", "list"), codes=frozenset({OK, DEVICE, BAD}))]
    out += [Case(a) for a in (("nosuch",), ("--nosuch",), ("--debug", "nosuch"), ("",),
                              (";rm -rf ~",), ("steer", "--help", "--nosuch"),
                              ("\udcff",))]
    return out


def cases() -> list[Case]:
    """Every case, in a fixed order, each with the fixtures its argv names."""
    table = [*issue_cases(), *_cases_steer(), *_cases_logs(), *_cases_studies(),
             *_cases_analysis(), *_cases_warmup_flow(), *_cases_network(),
             *_cases_network_3d(), *_cases_track(), *_cases_compare(), *_cases_rig(),
             *_cases_device_root(), *_cases_study(), *_cases_camera(), *_cases_steer_3d(),
             *_cases_sweep_3d()]
    return [Case(c.argv, c.codes, c.note, inputs_of(c.argv)) for c in table]


CAMERA_REGISTER = "0,0:0,0;10,0:1,0;0,10:0,-1"  # pixels to straight's mm (a valid affine map)


def _cases_camera() -> list[Case]:
    """swarm steer --camera's bad input (issue 31 item 5): a source that cannot be opened, a
    camera that is not there, --assimilate without a camera or out of range, swarm track's
    options out of range; each refused before the trial (and its log) starts."""
    reg = ("--register", CAMERA_REGISTER)
    framed = ("--camera", "frames", "--camera-fps", "10", *reg)
    out = [Case(_steer("--camera", source, *reg))
           for source in ("text.mp4", "nosuch.mp4", "existing-dir", "fifo.csv", "", "99",
                          "frames", "vessel.png", "\u2603.mp4", *SHELL[:3])]
    out.append(Case(_steer_logged("--camera", "nosuch.mp4", *reg, "--log", "cam.h5")))
    out += [Case(_steer(*framed, "--assimilate", v))
            for v in ("0", "-1", "nan", "inf", "1e308", "x", "")]
    out += [Case(_steer(opt, v)) for opt, v in (("--assimilate", "1"), ("--threshold", "20"),
                                                ("--register", CAMERA_REGISTER),
                                                ("--camera-fps", "10"), ("--roi", "0,0,5,5"))]
    out += [Case(_steer(*framed, opt, v)) for opt, v in (
        ("--camera-fps", "nan"), ("--camera-fps", "0"), ("--threshold", "300"),
        ("--threshold", "nan"), ("--min-area", "0"), ("--roi", "0,0,500,500"),
        ("--roi", "x"), ("--mask", "nosuch.png"), ("--mask", "notpng.png"),
        ("--background", "notpng.png"), ("--background", "nosuch"),
        ("--register-model", "nosuch"))]
    out += [Case(_steer("--camera", "frames", "--camera-fps", "10", *a))
            for a in ((), ("--mm-per-px", "0.01"), ("--mm-per-px", "nan"),
                      ("--register", "x"), ("--scale-bar", "1,2"),
                      ("--register", CAMERA_REGISTER, "--mm-per-px", "0.01"))]
    out.append(Case(_steer(*framed, "--assimilate", "1", "--backend", "cuda"),
                    codes=frozenset({BAD})))
    return out


def subprocess_cases() -> list[Case]:
    """About twenty cases run as real processes of python -m swarmcli: each of issue 29's
    crashes at exit (twice: they are intermittent), and one of each other kind."""
    table = cases()
    crashes = table[:6]
    others = [table[i] for i in (6, 9, 11, 13, 18, 29, 32, 33)]
    return [*crashes, *crashes, *others]


def _cases_study() -> list[Case]:
    """swarm study's bad input: what is no study or protocol, IDs that are no pseudonyms, and
    options that exclude each other; each refused before a study folder is touched."""
    out: list[Case] = []
    for study in ("nosuch", "existing-dir", "cfg-unknown.toml", "cfg-not-toml.toml",
                  "cfg-wrong-type.toml", "fifo.csv", "run.h5", "text.mp4", "", LONG_NAME):
        out.append(Case(("study", "run", study, "--participant", "P01", "--headless")))
        out += [Case(("study", command, study)) for command in ("status", "export")]
    for ident in ("jane.doe@example.org", "Alice", "Jane Doe", "../P01", "", "P01/x",
                  LONG_NAME, SURROGATES, *SHELL[:3]):
        out.append(Case(("study", "run", "existing-dir", "--participant", ident)))
    for args in (("--real-time",), ("--headless", "--input", "keyboard"),
                 ("--headless", "--input", "nosuch"), ("--json", "extra")):
        out.append(Case(("study", "run", "existing-dir", "--participant", "P01", *args)))
    out.append(Case(("study", "run", "existing-dir")))  # no --participant
    for name in ("existing.csv", "fifo.csv", "existing-dir/no/such", LONG_NAME, LONG_PATH,
                 "run.h5"):
        out.append(Case(("study", "init", name)))
    out.append(Case(("study", "export", "existing-dir", "--out", "existing.csv")))
    for study in ("nosuch", "existing-dir", "cfg-unknown.toml", "fifo.csv", "run.h5", ""):
        out.append(Case(("study", "analyse", study)))
        out.append(Case(("study", "power", study, "--effect", "a vs b: 10 pp")))
    for args in (("--effect", "nonsense"), ("--effect", "a vs b: 10 pp", "--participants", "1"),
                 ("--effect", "a vs b: 10 pp", "--repeats", "-1"),
                 ("--effect", "a vs b: 10 pp", "--alpha", "nan"), ()):
        out.append(Case(("study", "power", "existing-dir", *args)))
    for args in (("--report", "r.pdf", "--plots", "p"), ("--report", "r.md"),
                 ("--plots", "existing.csv")):
        out.append(Case(("study", "analyse", "existing-dir", *args)))
    for args in ((), ("--grid", "nosuch=1,2"), ("--grid", "reaction="), ("--grid", "x"),
                 ("--grid", "reaction=nan"), ("--seeds", "0"), ("--seeds", "1000")):
        out.append(Case(("study", "fit-operator", "existing-dir", *args)))
    out.append(Case(("study", "fit-operator", "nosuch")))
    for args in (("--participants", "0"), ("--participants", "x"), ("--prefix", "1x"),
                 ("--prefix", ""), ("--population", "nosuch.json"),
                 ("--population", "text.mp4"), ("--population", "fifo.csv")):
        out.append(Case(("study", "simulate", "existing-dir", *args)))
    out.append(Case(("study", "simulate", "nosuch")))
    # simulated studies for the power (--repeats, several sizes): checked before any folder
    for args in (("--participants", "4,x"), ("--participants", "4,1"), ("--repeats", "0"),
                 ("--repeats", "-1"), ("--participants", "4,6", "--repeats", "100000"),
                 ("--participants", "8", "--workers", "2"), ("--participants", "8", "--out",
                                                              "x"),
                 ("--participants", "8", "--force"), ("--participants", "4,6", "--dask",
                                                      "remote"),
                 ("--participants", "4,6", "--scheduler", "nohost"),
                 ("--participants", "4,6", "--workers", "0"),
                 ("--participants", "4,6", "--dask", "local", "--scheduler", "tcp://h:1"),
                 ("--participants", "4,6", "--prefix", "P"),
                 ("--participants", "4,6", "--out", "existing.csv"),
                 ("--participants", "4,6", "--out", "fifo.csv"), ("--seed", "-1")):
        out.append(Case(("study", "simulate", "existing-dir", *args)))
    out.append(Case(("study", "simulate", "nosuch", "--participants", "4,6", "--repeats", "2")))
    for args in (("--effect", "a vs b: 1 pp", "--workers", "2"),
                 ("--effect", "a vs b: 1 pp", "--dask", "local"), ("--effect", "a vs b"),
                 ("--effect", "a vs b: 1 pp", "--seed", "x")):
        out.append(Case(("study", "power", "existing-dir", *args)))
    return out


CHEAP_3D = {"--network": "tree5-3d", "--duration": "0.1", "--particles": "4"}


def _steer_3d(*args: str) -> tuple[str, ...]:
    return _with(["steer", "--headless", "--no-log"], CHEAP_3D, *args)


def _cases_steer_3d() -> list[Case]:
    """swarm steer in a 3-D network (issue 33 item 4): a third gradient component that is no
    number, or given for a 2-D network; what a 3-D trial cannot take (a rig's options, the
    cuda backend, a flow model or field, a start other than the clump, the 2-D autopilots,
    floor friction, --real-time live, the keyboard without a terminal); each refused before
    the trial starts."""
    out = [Case(_steer_3d("--input", v)) for v in (
        "constant:1,2,3,4", "constant:1,2,nan", "constant:1,2,inf", "constant:1,2,1e308",
        "constant:1,2,", "constant:,,", "constant:1,2,x", "autopilot:greedy",
        "autopilot:operator", "autopilot:nosuch", "autopilot:", "keyboard", "falcon:3")]
    out += [Case(_steer("--input", v)) for v in ("constant:1,2,3", "constant:0,0,0")]
    out += [Case(_steer_3d(*a)) for a in (
        ("--backend", "cuda"), ("--flow-model", "zero"), ("--start", "inlet"),
        ("--start", ""), ("--goal", "nosuch"), ("--goal", "in"), ("--trials", "2"),
        ("--floor-friction", "0.2"), ("--flow-field", "nosuch.npz"),
        ("--max-current", "5"), ("--dt", "40"), ("--gradient-limit", "1e308"))]
    # a 3-D CFD table as the flow (issue 33 item 2): every broken table, a 2-D field file, a
    # folder and a FIFO refused before the trial starts
    out += [Case(_steer_3d("--network", "tree5-3d", "--flow-field", f)) for f in (
        "cfd-garbage.csv", "cfd-empty.csv", "cfd-header.csv", "cfd-nan.csv", "cfd-one.csv",
        "cfd-binary.csv", "cfd.csv", "flow.npz", "existing-dir", "fifo.csv", "nosuch.csv")]
    out.append(Case(("steer", "--no-log", "--network", "tree5-3d", "--real-time")))
    out.append(Case(("steer", "--no-log", "--network", "tree5-3d", "--input", "keyboard")))
    return out


def _cases_sweep_3d() -> list[Case]:
    """swarm sweep and swarm sensitivity in a 3-D network (issue 33 item 6): what a 3-D trial
    cannot take, a 2-D autopilot or cohort, and an assumption with no 3-D meaning asked for
    by name; each refused before any trial runs."""
    sweep = {k: v for k, v in {**SWEEP_CHEAP, **CHEAP_3D}.items() if k != "--flow-model"}
    out = [Case(_with(["sweep"], sweep, *a)) for a in (
        ("--floor-friction", "0.2"), ("--start", "split"), ("--controller", "greedy"),
        ("--controller", "operator", "--participants", "2"), ("--rig", "ideal"),
        ("--flow-model", "poiseuille"), ("--vary", "flow-model=poiseuille,zero"),
        ("--backend", "cuda"), ("--goal", "o9"), ("--vary", "start=clump,split"))]
    study = ["sensitivity", "--workers", "1", "--trials", "1", "--out", "se", "--network",
             "tree5-3d", "--particles", "4", "--duration", "0.1"]
    out += [Case((*study, *a)) for a in (
        ("--assumption", "floor-friction"), ("--assumption", "dt,mesh-size"),
        ("--at", "start=split"), ("--floor-friction", "0.1"), ("--controller", "greedy"))]
    return out
