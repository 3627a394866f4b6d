"""Writes the DXF drawings the importer tests read (run: python tests/data/networks/make_dxf.py).

y-lines.dxf: a Y in mm on layer "channels": the inlet a LINE from (0, 10) to (10, 10), the
upper branch an LWPOLYLINE of constant width 0.6 mm to (25, 16) with one bulged (arc) segment,
the lower branch an ARC about (10, 0) of radius 10 from the junction down to (20, 0); a title
LINE and TEXT on layer "notes" that --layer channels leaves out. The LINE and the ARC have no
width of their own (--width).

outline.dxf: a T-shaped channel 1 mm wide drawn as a closed LWPOLYLINE outline (no width): the
bar from (0, 10) to (20, 10), the stem from (10, 10) down to (10, 0).
"""

from __future__ import annotations

from pathlib import Path

import ezdxf

HERE = Path(__file__).parent

# the upper branch: (10, 10) -> (14, 14) straight, a bulged segment to (20, 16), then (25, 16)
UPPER = [(10, 10, 0.0), (14, 14, -0.25), (20, 16, 0.0), (25, 16, 0.0)]

T_OUTLINE = [(0, 9.5), (9.5, 9.5), (9.5, 0), (10.5, 0), (10.5, 9.5), (20, 9.5), (20, 10.5),
             (0, 10.5)]


def new_drawing(insunits: int = 4):
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = insunits
    return doc


def y_lines(doc) -> None:
    doc.layers.add("channels")
    doc.layers.add("notes")
    msp = doc.modelspace()
    on = {"layer": "channels"}
    msp.add_line((0, 10), (10, 10), dxfattribs=on)
    msp.add_lwpolyline(UPPER, format="xyb", dxfattribs={**on, "const_width": 0.6})
    msp.add_arc((10, 0), 10, 0, 90, dxfattribs=on)
    msp.add_line((0, 22), (25, 22), dxfattribs={"layer": "notes"})
    msp.add_text("Y chip", dxfattribs={"layer": "notes", "height": 1.0}).set_placement((0, 23))


def outline(doc) -> None:
    doc.modelspace().add_lwpolyline(T_OUTLINE, close=True)


def main() -> None:
    doc = new_drawing()
    y_lines(doc)
    doc.saveas(HERE / "y-lines.dxf")
    doc = new_drawing()
    outline(doc)
    doc.saveas(HERE / "outline.dxf")


if __name__ == "__main__":
    main()
