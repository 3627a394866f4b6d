"""Tests of the terminal view: frames in in-memory rich consoles, status lines, LiveView."""

from __future__ import annotations

import dataclasses
import io
import json
import re

import numpy as np
import pytest
from rich.console import Console
from rich.style import Style
from rich.text import Text
from shapely import contains_xy

from swarmcli.core.network.vessels import load_network, parse_network
from swarmcli.view import canvas as cv
from swarmcli.view.terminal import LiveView, ViewState, compose, render, status_line

MM = 1e-3
SIZES = [(80, 24), (160, 48)]
NET = load_network("tree5")
DENSE_AT = (11.83, -2.5)  # mid vessel b2-o2: 40 chains in the network
SINGLE_AT = (7.165, 1.25)  # mid vessel b1-b3: 1 chain in the network
EXITED_AT = (11.83, 9.33)  # mid vessel b4-o5: 146 chains that left through outlets
INLET_AT = (1.5, 0.0)  # the clump: 13 chains that left through the inlet
EMPTY_AT = (10.58, -4.665)  # mid vessel b2-o1: nothing
EXITS = {"o1": 11, "o2": 22, "o3": 33, "o4": 77, "o5": 3}


def known_state(**changes) -> ViewState:
    parts = [(DENSE_AT, 40, 0), (SINGLE_AT, 1, 0), (INLET_AT, 13, 1)]
    parts += [(EXITED_AT, n, 2 + j) for j, n in enumerate(EXITS.values())]
    positions = np.concatenate([np.tile(np.multiply(at, MM), (n, 1)) for at, n, _ in parts])
    status = np.concatenate([np.full(n, s, dtype=np.int16) for _, n, s in parts])
    state = ViewState(
        network=NET, positions=positions, status=status, goal="o4",
        next_junction=NET.nodes["b3"], gradient_mT_per_m=(312.5, -125.0), limit_mT_per_m=500.0,
        outlet_counts=dict(EXITS), inlet=13, in_network=41, particles=200, trial_time_s=12.34,
        duration_s=60.0, trial_number=3, trials_planned=10, state="running", loop_rate_hz=19.87,
        jitter_ms=0.84, overruns=7, kernel_ms=1.23, input_name="keyboard",
        log_path="sessions/test.h5", message="goal o4 reached by 77",
        keys_help="arrows/WASD steer  +/- size  space start/stop  r reset  p pause  q quit")
    return dataclasses.replace(state, **changes)


def console(width: int, height: int, **kw) -> Console:
    return Console(file=io.StringIO(), width=width, height=height, force_terminal=True,
                   color_system="truecolor", **kw)


def screen(state: ViewState, width: int, height: int):
    """Render into an in-memory terminal; return the raw output and, per screen row, the plain
    text and the style of every cell (parsed back from the escape codes)."""
    con = console(width, height)
    con.print(render(state, width, height))
    raw = con.file.getvalue()
    rows = []
    for line in raw.split("\n")[:-1]:
        text = Text.from_ansi(line)
        styles = [Style()] * len(text.plain)
        for span in text.spans:
            style = Style.parse(span.style) if isinstance(span.style, str) else span.style
            for i in range(span.start, span.end):
                styles[i] = styles[i] + style
        rows.append((text.plain, styles))
    return raw, rows


def hue(style: Style) -> str | None:
    """The colour family of a cell's foreground: grey, green, blue, magenta, yellow or red."""
    if style.color is None:
        return None
    r, g, b = style.color.get_truecolor()
    if max(r, g, b) - min(r, g, b) < 40:
        return "grey"
    tests = {"green": g > r + 40 and g > b + 40, "blue": b > r + 40 and b > g + 40,
             "magenta": r > g + 40 and b > g + 40, "yellow": r > b + 40 and g > b + 40,
             "red": r > g + 40 and r > b + 40}
    for name, matches in tests.items():
        if matches:
            return name
    return "other"


def cell(frame, x_mm: float, y_mm: float) -> tuple[int, int]:
    r, c = frame.canvas.viewport.cell_of(x_mm * MM, y_mm * MM)
    return r + frame.origin[0], c + frame.origin[1]


def canvas_cells(frame, rows):
    """(row, col, char, style) of every canvas cell on the screen."""
    vp = frame.canvas.viewport
    r0, c0 = frame.origin
    for r in range(vp.rows):
        plain, styles = rows[r0 + r]
        for c in range(vp.cols):
            yield r0 + r, c0 + c, plain[c0 + c], styles[c0 + c]


@pytest.fixture(params=SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def size(request):
    return request.param


def test_frame_fits_the_terminal_exactly(size):
    width, height = size
    raw, rows = screen(known_state(), width, height)
    assert len(rows) == height
    assert all(len(plain) <= width for plain, _ in rows)
    assert compose(known_state(), width, height).side  # tree5 is about square: gauges beside it


@pytest.mark.parametrize("width,height", [(1, 1), (10, 5), (40, 12), (79, 23), (60, 60),
                                          (200, 20), (300, 90)])
def test_any_terminal_size_renders_within_bounds(width, height):
    _, rows = screen(known_state(), width, height)
    assert len(rows) == height
    assert max(len(plain) for plain, _ in rows) <= width


def test_tall_narrow_terminal_puts_the_gauges_below():
    frame = compose(known_state(), 60, 70)
    assert not frame.side
    text = "\n".join(plain for plain, _ in screen(known_state(), 60, 70)[1])
    assert re.search(r"gx\s+\+312\.5", text) and re.search(r"kernel 1\.23 ms", text)


def test_larger_terminal_shows_the_network_larger():
    small = compose(known_state(), 80, 24).canvas.viewport
    large = compose(known_state(), 160, 48).canvas.viewport
    assert large.scale > 1.8 * small.scale
    assert large.cols * large.rows > 3 * small.cols * small.rows


def test_viewport_keeps_aspect_and_centres_the_network(size):
    frame = compose(known_state(), *size)
    vp = frame.canvas.viewport
    minx, miny, maxx, maxy = NET.polygon.bounds
    corners = vp.to_dots(np.array([[minx, maxy], [maxx, miny]]))
    wide, high = vp.dots
    (x0, y0), (x1, y1) = corners
    assert 0 < x0 < x1 < wide and 0 < y0 < y1 < high
    assert (x1 - x0) / (y1 - y0) == pytest.approx((maxx - minx) / (maxy - miny))
    assert (x0 + x1) / 2 == pytest.approx(wide / 2) and (y0 + y1) / 2 == pytest.approx(high / 2)


def test_outline_dots_present_at_every_vertex(size):
    state = known_state()
    frame = compose(state, *size)
    _, rows = screen(state, *size)
    vp = frame.canvas.viewport
    ring = np.asarray(NET.polygon.exterior.coords)
    dots = vp.to_dots(ring).astype(int)
    for ix, iy in dots:
        r, c = iy // cv.DOTS_Y + frame.origin[0], ix // cv.DOTS_X + frame.origin[1]
        ch = rows[r][0][c]
        assert 0x2800 < ord(ch) <= 0x28FF
        assert (ord(ch) - cv.BRAILLE) & int(cv.DOT_BITS[iy % cv.DOTS_Y, ix % cv.DOTS_X])
    outline = [1 for *_, style in canvas_cells(frame, rows) if hue(style) == "grey"]
    assert len(outline) > 60


def test_particles_drawn_where_placed_and_only_there(size):
    state = known_state()
    frame = compose(state, *size)
    _, rows = screen(state, *size)
    counts = frame.canvas.counts
    assert counts.sum() == 41  # the chains in the network; the exited ones are not drawn
    r, c = cell(frame, *DENSE_AT)
    assert counts[r, c] == 40 and frame.canvas.layers[r, c] == cv.PARTICLES_DENSE
    dense = rows[r][1][c]
    assert dense.bold and dense.bgcolor is not None and ord(rows[r][0][c]) > 0x2800
    r1, c1 = cell(frame, *SINGLE_AT)
    assert counts[r1, c1] == 1 and frame.canvas.layers[r1, c1] == cv.PARTICLES_1
    single = rows[r1][1][c1]
    assert single.dim and not single.bold and hue(single) == "yellow"
    drawn = {(rr, cc) for rr, cc, _, style in canvas_cells(frame, rows)
             if hue(style) == "yellow" or style.bgcolor is not None}
    assert drawn == {(r, c), (r1, c1)}
    for at in (EXITED_AT, INLET_AT, EMPTY_AT):
        assert counts[cell(frame, *at)] == 0


def test_goal_cap_is_green_and_only_the_goal(size):
    state = known_state()
    frame = compose(state, *size)
    _, rows = screen(state, *size)
    caps = {cap.label: cap for cap in NET.caps}
    goal = caps["o4"]
    ends = [cell(frame, x / MM, y / MM) for x, y in (goal.a, goal.b)]
    for r, c in ends:
        assert hue(rows[r][1][c]) == "green"
    greens = [(r, c, ch) for r, c, ch, style in canvas_cells(frame, rows)
              if hue(style) == "green"]
    near = [(r, c) for r, c, ch in greens if ch not in "o4"]
    assert all(min(e[0] for e in ends) - 1 <= r <= max(e[0] for e in ends) + 1
               and min(e[1] for e in ends) - 1 <= c <= max(e[1] for e in ends) + 1
               for r, c in near)
    assert "o4" in "".join(ch for *_, ch in greens)  # the goal's name beside its cap
    for label in ("o1", "o2", "o3", "o5", "inlet"):
        mid = np.mean([caps[label].a, caps[label].b], axis=0) / MM
        r, c = cell(frame, *mid)
        assert hue(rows[r][1][c]) != "green"


def test_next_junction_marked_in_blue(size):
    state = known_state()
    frame = compose(state, *size)
    _, rows = screen(state, *size)
    jr, jc = cell(frame, NET.nodes["b3"][0] / MM, NET.nodes["b3"][1] / MM)
    blue = [(r, c) for r, c, _, style in canvas_cells(frame, rows)
            if hue(style) == "blue"]
    assert blue and all(abs(r - jr) <= 2 and abs(c - jc) <= 3 for r, c in blue)
    _, rows = screen(dataclasses.replace(state, next_junction=None), *size)
    assert not [1 for *_, style in canvas_cells(frame, rows) if hue(style) == "blue"]


@pytest.mark.parametrize("gradient,rows_sign,cols_sign", [
    ((400.0, 0.0), 0, 1), ((-250.0, 0.0), 0, -1), ((0.0, 400.0), -1, 0),
    ((-300.0, -300.0), 1, -1)])
def test_input_line_points_along_the_gradient(size, gradient, rows_sign, cols_sign):
    state = known_state(gradient_mT_per_m=gradient, next_junction=None,
                        positions=np.zeros((0, 2)), status=np.zeros(0, np.int16))
    frame = compose(state, *size)
    _, rows = screen(state, *size)
    vp = frame.canvas.viewport
    cr, cc = vp.cell_of(*vp.centre)
    magenta = [(r - cr, c - cc) for r, c, _, style in canvas_cells(frame, rows)
               if hue(style) == "magenta"]
    assert len(magenta) >= 5
    for dr, dc in magenta:
        assert np.sign(dr) in (0, rows_sign) and np.sign(dc) in (0, cols_sign)
    # length: |g| / limit of the canvas's half-size (in dots), from the centre
    frac = np.hypot(*gradient) / 500.0
    wide, high = vp.dots
    far = max(np.hypot(dr * cv.DOTS_Y, dc * cv.DOTS_X) for dr, dc in magenta)
    assert far == pytest.approx(frac * min(wide, high) / 2, abs=5)


def test_zero_input_draws_only_the_centre():
    state = known_state(gradient_mT_per_m=(0.0, 0.0), next_junction=None)
    canvas = compose(state, 80, 24).canvas
    vp = canvas.viewport
    assert {tuple(rc) for rc in np.argwhere(canvas.layers == cv.INPUT)} <= {vp.cell_of(*vp.centre)}


def test_every_gauge_shows_its_value(size):
    _, rows = screen(known_state(), *size)
    text = "\n".join(plain for plain, _ in rows)
    expected = [
        r"gx\s+\+312\.5", r"gy\s+-125\.0", r"\|g\|\s+336\.6", r"limit 500\b",
        r"o1\s+11\s+5\.5%", r"o2\s+22\s+11\.0%", r"o3\s+33\s+16\.5%", r"o4\s+goal\s+77\s+38\.5%",
        r"o5\s+3\s+1\.5%", r"inlet\s+13\s+6\.5%", r"network\s+41\s+20\.5%", r"200 in all",
        r"12\.3 / 60\.0 s", r"trial 3 of 10", r"● running", r"19\.9 Hz", r"jitter 0\.84 ms",
        r"overruns 7\b", r"kernel 1\.23 ms", r"input keyboard", r"sessions/test\.h5",
        r"goal o4 reached by 77", r"arrows/WASD steer .* q quit", r"tree5 → goal o4",
    ]
    for pattern in expected:
        assert re.search(pattern, text), pattern


def test_gradient_bars_fill_towards_the_sign_and_turn_red_at_the_limit():
    _, rows = screen(known_state(), 80, 24)
    line = {plain.split("│")[-1].split()[0]: (plain, styles) for plain, styles in rows
            if "│" in plain and plain.split("│")[-1].strip()}
    left, right = line["gx"][0].split("┼")
    assert "█" not in left and right.lstrip("│").startswith("█")
    left, right = line["gy"][0].split("┼")
    assert left.rstrip().endswith("█") and "█" not in right
    plain, styles = line["|g|"]
    assert hue(styles[plain.index("336.6")]) == "magenta"
    _, rows = screen(known_state(gradient_mT_per_m=(300.0, -400.0)), 80, 24)
    plain, styles = next((p, s) for p, s in rows if "|g|" in p)
    assert hue(styles[plain.index("500.0")]) == "red"


def test_untrusted_text_cannot_inject_escape_codes():
    state = known_state(message="\x1b[2Jboom\x07", input_name="k\x1b]0;x\x07",
                        log_path="a\nb.h5")
    raw, rows = screen(state, 80, 24)
    assert "\x1b[2J" not in raw and "\x07" not in raw and "\x1b]0;" not in raw
    assert any("?[2Jboom?" in plain for plain, _ in rows)


def test_many_outlets_share_lines_and_all_gauges_stay_visible():
    nodes = {"in": [0, 0], "hub": [5, 0]}
    vessels = [{"from": "in", "to": "hub", "width": 1.0}]
    for k in range(12):
        a = np.radians(-80 + k * 160 / 11)
        nodes[f"out{k}"] = [5 + 8 * np.cos(a), 8 * np.sin(a)]
        vessels.append({"from": "hub", "to": f"out{k}", "width": 0.4})
    outlets = [f"out{k}" for k in range(12)]
    net = parse_network(json.dumps({"format": "swarm-network", "version": 1, "nodes": nodes,
                                    "vessels": vessels, "inlet": "in", "outlets": outlets}))
    state = known_state(network=net, goal="out7", next_junction=(5 * MM, 0.0),
                        outlet_counts={o: 100 + k for k, o in enumerate(outlets)},
                        positions=np.zeros((0, 2)), status=np.zeros(0, np.int16))
    _, rows = screen(state, 80, 24)
    text = "\n".join(plain for plain, _ in rows)
    for k in range(12):
        assert re.search(rf"out{k}{'[*]' if k == 7 else ''}\s+{100 + k}\b", text), k
    assert re.search(r"kernel 1\.23 ms", text) and re.search(r"input keyboard", text)


def test_status_line_is_plain_and_holds_the_key_numbers():
    line = status_line(known_state(message="\x1b[31mred"))
    assert "\x1b" not in line and "\n" not in line and line.isprintable()
    for part in ("trial 3/10 running", "t=12.3/60.0s", "g=(+312.5,-125.0)", "|g|=336.6/500 mT/m",
                 "o1=11", "o2=22", "o3=33", "o4*=77", "o5=3", "inlet=13", "network=41/200",
                 "loop=19.9Hz", "jitter=0.84ms", "overruns=7", "kernel=1.23ms"):
        assert part in line, part
    assert "trial 3 paused" in status_line(known_state(state="paused", trials_planned=None))


def test_many_particles_counted_per_cell():
    rng = np.random.default_rng(1)
    minx, miny, maxx, maxy = NET.polygon.bounds
    pts = rng.uniform([minx, miny], [maxx, maxy], (400_000, 2))
    pts = pts[contains_xy(NET.polygon, pts[:, 0], pts[:, 1])][:100_000]
    status = np.zeros(len(pts), np.int16)
    status[::10] = 3
    state = known_state(positions=pts, status=status)
    for width, height in SIZES:
        canvas = compose(state, width, height).canvas
        assert canvas.counts.sum() == np.count_nonzero(status == 0)
        assert (canvas.layers == cv.PARTICLES_DENSE).sum() > 20


def test_liveview_prints_plain_lines_at_most_once_a_second():
    con = Console(file=io.StringIO(), force_terminal=False, width=80)
    now = [0.0]
    with LiveView(con, plain_every_s=1.0, clock=lambda: now[0]) as view:
        for k in range(26):  # 2.5 s at 10 Hz
            now[0] = k / 10
            view.update(known_state(trial_time_s=k / 10))
    lines = con.file.getvalue().splitlines()
    assert lines == [status_line(known_state(trial_time_s=t)) for t in (0.0, 1.0, 2.0)]
    assert "\x1b" not in con.file.getvalue()


def test_liveview_on_a_terminal_draws_only_inside_the_with_block():
    con = console(80, 24)
    view = LiveView(con)
    view.update(known_state())
    assert con.file.getvalue() == ""
    with view:
        view.update(known_state(trial_time_s=1.0))
        view.update(known_state(trial_time_s=2.0))
    raw = con.file.getvalue()
    assert raw.count("\x1b[H") >= 2 and "2.0 / 60.0 s" in raw  # one full redraw per update


@pytest.mark.parametrize("error", [RuntimeError, KeyboardInterrupt])
def test_liveview_restores_the_terminal_on_exceptions(error):
    con = console(80, 24)
    with pytest.raises(error), LiveView(con) as view:
        view.update(known_state())
        assert con.is_alt_screen
        raise error()
    raw = con.file.getvalue()
    assert not con.is_alt_screen
    assert raw.index("\x1b[?1049h") < raw.index("trial 3 of 10") < raw.rindex("\x1b[?1049l")
    assert raw.rindex("\x1b[?25h") > raw.rindex("\x1b[?25l")  # the cursor is shown again
