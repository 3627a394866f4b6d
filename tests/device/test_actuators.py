"""Currents out to a rig (issue 31, item 4): swarmcli.device.actuators against the fake rig of
fake_rig.py, a TCP server in a process of its own that records every line it gets. The rate
and order of the lines, the zero currents last after each kind of fault (a missed
acknowledgement, a dropped connection, an exception in the caller, KeyboardInterrupt, SIGTERM
and SIGHUP to a process using an actuator), the entry-point plugins, bad specs, and
``swarm rig ping``."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from swarmcli.cli.app import app
from swarmcli.device.actuators import Actuator, available, open_actuator
from swarmcli.device.actuators.ping import ping
from swarmcli.errors import DeviceLostError, ParameterError

ROOT = Path(__file__).resolve().parents[2]
FAKE_RIG = Path(__file__).with_name("fake_rig.py")
COILS = [f"coil_{i}" for i in range(8)]
CURRENTS = np.linspace(-2.0, 3.5, 8)


class FakeRig:
    """One fake rig process: its port and what it recorded."""

    def __init__(self, folder: Path, *options: str):
        self.record = folder / f"rig-{time.monotonic_ns()}.jsonl"
        self.proc = subprocess.Popen(
            [sys.executable, str(FAKE_RIG), "--record", str(self.record), "--lifetime", "60",
             *options], stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.port = int(self.proc.stdout.readline())
        self.spec = f"tcp:127.0.0.1:{self.port}"

    def lines(self, at_least: int = 0, wait_s: float = 5.0) -> list[dict]:
        """The records so far (waiting up to wait_s for at_least of them)."""
        deadline = time.monotonic() + wait_s
        while True:
            text = self.record.read_text() if self.record.exists() else ""
            rows = [json.loads(r) for r in text.splitlines() if r.endswith("}")]
            if len(rows) >= at_least or time.monotonic() > deadline:
                for r in rows:
                    r.update(json.loads(r["line"]))
                return rows
            time.sleep(0.02)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.wait(10)
        if self.proc.stdout is not None:
            self.proc.stdout.close()


@pytest.fixture
def rig(tmp_path):
    started: list[FakeRig] = []

    def start(*options: str) -> FakeRig:
        started.append(FakeRig(tmp_path, *options))
        return started[-1]

    yield start
    for r in started:
        r.stop()


def _zero_last(rows: list[dict], n_coils: int = 8) -> dict:
    last = rows[-1]
    assert last["currents_A"] == [0.0] * n_coils, rows[-3:]
    assert last["seq"] == max(r["seq"] for r in rows) and \
        [r["seq"] for r in rows].count(last["seq"]) == 1, "the zero has a seq of its own"
    return last


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# -- rate, order, the zero ------------------------------------------------------------------

def test_twenty_lines_at_20_hz_arrive_at_20_hz_in_order_then_the_zero(rig):
    fake = rig()
    with open_actuator(fake.spec, COILS) as actuator:
        result = ping(actuator, CURRENTS, 1.0)
    assert actuator.zeroed
    rows = fake.lines(21)
    assert [r["seq"] for r in rows] == list(range(21))  # nothing lost, nothing twice
    assert all(r["currents_A"] == list(CURRENTS) for r in rows[:20])  # exactly as sent
    _zero_last(rows)
    assert rows[-1]["t"] == rows[-2]["t"] == pytest.approx(0.95)
    arrivals = np.array([r["arrival_s"] for r in rows[:20]])
    gaps = np.diff(arrivals)
    assert np.median(gaps) == pytest.approx(0.05, abs=0.005)
    assert (arrivals[-1] - arrivals[0]) == pytest.approx(0.95, abs=0.05)
    assert result.lines == 20 and len(result.round_trips_s) == 20
    assert result.summary()["round_trip_ms"]["median"] < 50


def test_close_without_a_line_still_sends_the_zero_with_seq_0(rig):
    fake = rig()
    with open_actuator(fake.spec, COILS[:3]):
        pass
    rows = fake.lines(1)
    assert [(r["seq"], r["currents_A"]) for r in rows] == [(0, [0.0, 0.0, 0.0])]


def test_bad_currents_or_seq_send_nothing(rig):
    fake = rig()
    with open_actuator(fake.spec, COILS) as actuator:
        actuator.send(0.0, 3, CURRENTS)
        for bad in (CURRENTS[:7], np.r_[CURRENTS[:7], np.nan], "x", np.ones((2, 8))):
            with pytest.raises(ParameterError, match="8 finite numbers in A"):
                actuator.send(0.05, 4, bad)
        with pytest.raises(ParameterError, match="above the last one, 3"):
            actuator.send(0.05, 3, CURRENTS)
        with pytest.raises(ParameterError, match="finite number of seconds"):
            actuator.send(float("inf"), 4, CURRENTS)
        actuator.send(0.05, 4, CURRENTS)  # still usable: nothing went out
    assert [r["seq"] for r in fake.lines(3)] == [3, 4, 5]


# -- faults: the zero last ------------------------------------------------------------------

def test_a_missed_acknowledgement_stops_the_sends_and_the_zero_goes_last(rig):
    fake = rig("--stall-after", "5")
    actuator = open_actuator(fake.spec + "?timeout=0.1", COILS)
    with pytest.raises(DeviceLostError) as caught, actuator:
        for seq in range(100):
            actuator.send(seq * 0.05, seq, CURRENTS)
    message = str(caught.value)
    assert "did not acknowledge seq 5 within 0.1 s" in message and "\n" not in message
    assert not actuator.zeroed  # the stalled rig acknowledged no zero either
    rows = fake.lines(7)
    assert [r["seq"] for r in rows] == [0, 1, 2, 3, 4, 5, 6]  # nothing more after the fault
    _zero_last(rows)


def test_a_send_after_a_fault_raises_again_and_sends_nothing(rig):
    fake = rig("--stall-after", "1")
    with open_actuator(fake.spec + "?timeout=0.05", COILS) as actuator:
        actuator.send(0.0, 0, CURRENTS)
        with pytest.raises(DeviceLostError):
            actuator.send(0.05, 1, CURRENTS)
        with pytest.raises(DeviceLostError, match="the actuator stopped there"):
            actuator.send(0.1, 2, CURRENTS)
        with pytest.raises(DeviceLostError, match="seq 2"):  # the zero was not acknowledged
            actuator.close()  # (its seq is the one after the last line sent)
    assert [r["seq"] for r in fake.lines(3)] == [0, 1, 2]


def test_a_dropped_connection_is_lost_and_the_zero_goes_out_on_a_new_one(rig):
    fake = rig("--drop-after", "5")
    actuator = open_actuator(fake.spec, COILS)
    with pytest.raises(DeviceLostError) as caught, actuator:
        for seq in range(100):
            actuator.send(seq * 0.05, seq, CURRENTS)
            time.sleep(0.01)
    assert "seq 5" in str(caught.value) and "\n" not in str(caught.value)
    assert actuator.zeroed
    rows = fake.lines(6)
    assert [(r["connection"], r["seq"]) for r in rows] == [(0, s) for s in range(5)] + [(1, 6)]
    _zero_last(rows)


def test_a_rig_gone_after_dropping_leaves_close_quick_and_says_so(rig):
    fake = rig("--drop-after", "2", "--gone-after-drop")
    actuator = open_actuator(fake.spec, COILS)
    actuator.__enter__()
    actuator.send(0.0, 0, CURRENTS)
    actuator.send(0.05, 1, CURRENTS)
    fake.proc.wait(5)
    with pytest.raises(DeviceLostError):
        actuator.send(0.1, 2, CURRENTS)
    start = time.monotonic()
    with pytest.raises(DeviceLostError, match="cannot connect"):
        actuator.__exit__(None, None, None)
    assert time.monotonic() - start < 1.0 and not actuator.zeroed


@pytest.mark.parametrize("error", [RuntimeError("a bug in the caller"), KeyboardInterrupt()])
def test_an_exception_in_the_caller_passes_and_the_zero_goes_last(rig, error):
    fake = rig()
    with pytest.raises(type(error)), open_actuator(fake.spec, COILS) as actuator:
        for seq in range(3):
            actuator.send(seq * 0.05, seq, CURRENTS)
        raise error
    assert actuator.zeroed
    rows = fake.lines(4)
    assert [r["seq"] for r in rows] == [0, 1, 2, 3]
    _zero_last(rows)


def test_a_refused_connection_is_one_line():
    with pytest.raises(DeviceLostError, match=r"cannot connect to the rig at tcp:127\.0\.0\.1:"
                       r"\d+: Connection refused$"):
        open_actuator(f"tcp:127.0.0.1:{_free_port()}", COILS)


def _as_in_a_terminal() -> None:
    """The child's SIGINT and SIGHUP at their defaults, as in a terminal (a background job
    ignores SIGINT, and nohup SIGHUP; an ignored signal stays ignored)."""
    for s in (signal.SIGINT, signal.SIGHUP):
        signal.signal(s, signal.SIG_DFL)


USER = textwrap.dedent("""
    import sys, numpy as np
    from swarmcli.device.actuators import open_actuator
    with open_actuator(sys.argv[1], ["a", "b", "c"]) as rig:
        for seq in range(100000):
            rig.send(seq * 0.01, seq, np.array([1.0, -2.0, 0.5]))
""")


def _signal_when_sending(fake: FakeRig, argv: list[str], signum: int) -> subprocess.Popen:
    proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_as_in_a_terminal)
    try:
        assert len(fake.lines(5, wait_s=30)) >= 5, proc.poll()
        proc.send_signal(signum)
        proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_or_sighup_to_a_plain_script_using_an_actuator_sends_the_zero_last(rig,
                                                                                  signum):
    """The script installs no handler: the actuator turns the signal into an exception while
    it is open, so that its __exit__ runs."""
    fake = rig()
    proc = _signal_when_sending(fake, [sys.executable, "-c", USER, fake.spec], signum)
    assert proc.returncode == 1  # the uncaught Terminated, after the zero
    rows = fake.lines()
    assert rows[-2]["currents_A"] == [1.0, -2.0, 0.5]
    _zero_last(rows, 3)


@pytest.mark.parametrize("signum, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_signal_to_swarm_rig_ping_sends_the_zero_last(rig, signum, code):
    fake = rig()
    argv = [sys.executable, "-m", "swarmcli", "rig", "ping", "--actuator", fake.spec,
            "--coils", "3", "--currents", "1,-2,0.5", "--seconds", "60"]
    proc = _signal_when_sending(fake, argv, signum)
    assert proc.returncode == code
    rows = fake.lines()
    assert rows[-2]["currents_A"] == [1.0, -2.0, 0.5]
    _zero_last(rows, 3)


# -- plugins --------------------------------------------------------------------------------

PLUGIN = textwrap.dedent("""
    from swarmcli.device.actuators import Actuator

    SENT = []

    class Recorder(Actuator):
        def __init__(self, args, coils):
            super().__init__(coils)
            self.args = args

        def transmit(self, t_s, seq, currents_A, final):
            SENT.append((seq, list(currents_A), final))

        def describe(self):
            return f"recorder {self.args}"

    def make(args, coils):
        return Recorder(args, coils)

    def wrong(args, coils):
        return object()

    class Buggy(Recorder):
        def transmit(self, t_s, seq, currents_A, final):
            SENT.append((seq, list(currents_A), final))
            raise OSError("the amplifier's driver failed")

    def buggy(args, coils):
        return Buggy(args, coils)
""")


@pytest.fixture
def plugin_on_path(tmp_path, monkeypatch):
    """A distribution that declares actuators in entry_points.txt, found on sys.path."""
    (tmp_path / "swarm_test_rig_plugin.py").write_text(PLUGIN)
    info = tmp_path / "swarm_test_rig_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: swarm-test-rig-plugin\n"
                                   "Version: 1.0\n")
    (info / "entry_points.txt").write_text(
        "[swarmcli.actuators]\nrecorder = swarm_test_rig_plugin:make\n"
        "wrong = swarm_test_rig_plugin:wrong\nbroken = swarm_test_no_such_module:make\n"
        "null = swarm_test_rig_plugin:make\nbuggy = swarm_test_rig_plugin:buggy\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("swarm_test_rig_plugin", None)


def test_a_plugin_from_an_entry_point_gets_its_args_and_the_rules(plugin_on_path):
    with open_actuator("recorder:box=3:fast", ["x", "y"]) as actuator:
        assert actuator.describe() == "recorder box=3:fast"
        actuator.send(0.0, 7, [1.0, 2.0])
        with pytest.raises(ParameterError):
            actuator.send(0.05, 8, [1.0])  # the base class checks for the plugin
    import swarm_test_rig_plugin

    assert swarm_test_rig_plugin.SENT == [(7, [1.0, 2.0], False), (8, [0.0, 0.0], True)]
    assert "recorder[:ARGS] (plugin swarm_test_rig_plugin:make)" in available()


def test_a_plugin_whose_transmit_fails_sends_nothing_more_but_tries_the_zero(plugin_on_path):
    with pytest.raises(OSError, match="driver failed"), \
            open_actuator("buggy", ["x"]) as actuator:
        with pytest.raises(OSError):
            actuator.send(0.0, 0, [1.0])
        with pytest.raises(DeviceLostError, match="OSError: the amplifier's driver failed"):
            actuator.send(0.05, 1, [1.0])  # nothing goes out
        raise OSError("driver failed, and the zero too: the caller's error is the one seen")
    with pytest.raises(DeviceLostError, match="the zero currents could not be sent: OSError"):
        with open_actuator("buggy", ["x"]):
            pass
    import swarm_test_rig_plugin

    assert swarm_test_rig_plugin.SENT == [(0, [1.0], False), (1, [0.0], True), (0, [0.0], True)]


def test_plugins_that_fail_and_a_built_in_name_taken(plugin_on_path):
    with pytest.raises(ParameterError, match="returned object, not a swarmcli"):
        open_actuator("wrong", ["x"])
    with pytest.raises(ParameterError, match="cannot be loaded: ModuleNotFoundError"):
        open_actuator("broken:1", ["x"])
    assert "null: 1 coils" in open_actuator("null", ["x"]).describe()  # the built-in wins
    with pytest.raises(ParameterError, match="available: tcp:HOST:PORT.*null; log:FILE; "
                       "broken.*recorder"):
        open_actuator("nosuch:1", ["x"])


# -- bad specs ------------------------------------------------------------------------------

@pytest.mark.parametrize("spec, says", [
    ("", "allowed: tcp:HOST:PORT"),
    ("nosuch", "unknown name 'nosuch'; available: tcp:HOST:PORT"),
    ("TCP:localhost:5555", "unknown name 'TCP'"),
    ("tcp", "no HOST:PORT"),
    ("tcp:localhost", "no HOST:PORT"),
    ("tcp::5555", "no HOST:PORT"),
    ("tcp:localhost:0", "port '0'; allowed: 1 to 65535"),
    ("tcp:localhost:65536", "port '65536'"),
    ("tcp:localhost:-1", "port '-1'"),
    ("tcp:localhost:5x", "port '5x'"),
    ("tcp:localhost:5555?timeout=0", "timeout='0'; allowed: above 0"),
    ("tcp:localhost:5555?timeout=nan", "timeout='nan'"),
    ("tcp:localhost:5555?timeout=1e9", "timeout='1e9'"),
    ("tcp:localhost:5555?timeout", "option 'timeout'; allowed: timeout=SECONDS"),
    ("tcp:localhost:5555?retries=3", "option 'retries=3'"),
    ("null:x", "null takes no arguments"),
    ("log:", "log: no file"),
])
def test_a_bad_spec_is_one_line(spec, says):
    with pytest.raises(ParameterError) as caught:
        open_actuator(spec, COILS)
    assert says in str(caught.value) and "\n" not in str(caught.value)


def test_bad_coils_and_log_files(tmp_path):
    for coils in ([], ["a", "a"], ["a", ""], "ab"):
        with pytest.raises(ParameterError, match="actuator coils"):
            open_actuator("null", coils)  # type: ignore[arg-type]
    taken = tmp_path / "taken.jsonl"
    taken.write_text("keep")
    with pytest.raises(ParameterError, match="exists already"):
        open_actuator(f"log:{taken}", COILS)
    assert taken.read_text() == "keep"
    with pytest.raises(ParameterError, match="does not exist"):
        open_actuator(f"log:{tmp_path / 'no' / 'x.jsonl'}", COILS)
    assert not (tmp_path / "no").exists()


def test_log_writes_the_lines_a_rig_would_get_and_null_drops_them(tmp_path):
    path = tmp_path / "currents.jsonl"
    with open_actuator(f"log:{path}", ["a", "b"]) as actuator:
        actuator.send(0.5, 10, np.array([1.25, -0.1]))
    assert [json.loads(r) for r in path.read_text().splitlines()] == [
        {"t": 0.5, "seq": 10, "currents_A": [1.25, -0.1]},
        {"t": 0.5, "seq": 11, "currents_A": [0.0, 0.0]}]
    with open_actuator("null", ["a"]) as null:
        null.send(0.0, 0, [5.0])
    assert null.zeroed and null.sent == 2 and isinstance(null, Actuator)


# -- swarm rig ping -------------------------------------------------------------------------

def swarm(*args: str):
    return CliRunner().invoke(app, list(args))


def test_rig_ping_reports_round_trips_and_ends_with_zeros(rig):
    fake = rig()
    result = swarm("rig", "ping", "--actuator", fake.spec, "--coils", "2", "--seconds", "0.5",
                   "--currents", "0.5,-0.5")
    assert result.exit_code == 0, result.output
    assert "sent 10 lines at 20 Hz" in result.stdout and "round trip median" in result.stdout
    assert "p99" in result.stdout and "zero currents sent last (seq 10, acknowledged)" in \
        result.stdout
    rows = fake.lines(11)
    assert [r["currents_A"] for r in rows] == [[0.5, -0.5]] * 10 + [[0.0, 0.0]]
    doc = json.loads(swarm("rig", "ping", "--actuator", fake.spec, "--coils", "2",
                           "--seconds", "0.1", "--json").stdout)
    assert doc["lines"] == 2 and doc["acknowledged"] == 2 and doc["currents_A"] == [0, 0]
    assert set(doc["round_trip_ms"]) == {"median", "p99", "max"} and doc["zero_last"]["sent"]


@pytest.mark.parametrize("args, says", [
    (("--actuator", "nosuch", "--coils", "2"), "unknown name 'nosuch'"),
    (("--actuator", "null", "--coils", "0"), "--coils 0: allowed: 1 to 64"),
    (("--actuator", "null", "--coils", "2", "--currents", "1"), "--currents '1': allowed: 2"),
    (("--actuator", "null", "--coils", "1", "--currents", "nan"), "--currents 'nan'"),
    (("--actuator", "null", "--coils", "1", "--seconds", "0"), "--seconds 0.0: allowed"),
])
def test_rig_ping_bad_input_is_one_line_exit_2(args, says):
    result = swarm("rig", "ping", *args)
    assert result.exit_code == 2 and says in result.stderr, result.output
    assert len(result.stderr.strip().splitlines()) == 1


def test_rig_ping_to_a_rig_that_is_not_there_is_exit_3():
    result = swarm("rig", "ping", "--actuator", f"tcp:127.0.0.1:{_free_port()}", "--coils", "2")
    assert result.exit_code == 3 and "Connection refused" in result.stderr


def test_ping_keeps_its_deadlines_and_a_late_line_is_not_followed_by_a_burst():
    """On a simulated clock: line 3 takes 0.12 s to go out; the next goes at the next
    deadline still ahead (t 0.3), the times of all lines stay on the 50 ms grid."""
    now = [0.0]

    class Slow(Actuator):
        def transmit(self, t_s, seq, currents_A, final):
            now[0] += 0.12 if seq == 3 else 0.001
            self.round_trip_s = 0.001

        def describe(self):
            return "slow"

    def sleep(s):
        assert s >= 0
        now[0] += s

    with Slow(["a"]) as actuator:
        sent = []
        actuator.transmit = lambda t, seq, c, final, f=actuator.transmit: (  # type: ignore
            sent.append(t), f(t, seq, c, final))
        result = ping(actuator, np.zeros(1), 0.4, clock=lambda: now[0], sleep=sleep)
    assert sent == [0.0, 0.05, 0.1, 0.15, 0.3, 0.35, 0.4, 0.45, 0.45]  # the zero: last t
    assert result.lines == 8 and len(result.round_trips_s) == 8


def _scripted_rig(answers: list):
    """A rig in a thread that answers each line it gets with the next of ``answers`` (bytes,
    or a tuple of pieces sent 20 ms apart)."""
    import threading

    server = socket.create_server(("127.0.0.1", 0))
    got: list[bytes] = []

    def run():
        conn, _ = server.accept()
        with conn, conn.makefile("rb") as lines, contextlib.suppress(OSError):  # reset
            for answer in answers:
                line = lines.readline()
                if not line:
                    return
                got.append(line)
                for piece in answer if isinstance(answer, tuple) else (answer,):
                    conn.sendall(piece)
                    time.sleep(0.02)
            got.extend(lines.readlines())

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return f"tcp:127.0.0.1:{server.getsockname()[1]}?timeout=0.5", got, server


@pytest.mark.parametrize("answer, says", [
    (b"hello\n", "answered seq 1 wrongly: 'hello' is not JSON"),
    (b'{"ack": "1"}\n', "is not an acknowledgement"),
    (b'{"ack": 99}\n', "acknowledged seq 99, which was never sent"),
    (b'{"error": "coil 3\\nover temperature"}\n', "the rig refused: coil 3 over temperature"),
    (b"x" * 70_000, "more than 65536 bytes without a line end"),
])
def test_an_answer_that_is_no_acknowledgement_stops_the_sends(answer, says):
    """One line each; the zero goes out after it: on the same connection where the rig
    answered in lines, on a new one where its stream is garbage (here nobody accepts that
    one, so the zero is not acknowledged)."""
    spec, got, server = _scripted_rig([b'{"ack": 0}\n', answer, b'{"ack": 2}\n'])
    with server, pytest.raises(DeviceLostError) as caught, \
            open_actuator(spec, ["a"]) as actuator:
        actuator.send(0.0, 0, [1.0])
        actuator.send(0.05, 1, [1.0])
    assert says in str(caught.value) and "\n" not in str(caught.value)
    garbage = b"{" not in answer
    assert actuator.zeroed is not garbage and actuator.connects == 1 + garbage


def test_late_acknowledgements_and_split_answers_are_read_right():
    spec, got, server = _scripted_rig([b'{"ack": 0}\n{"ac', b'k": 0}\n\n{"ack": 1}\n',
                                       (b'{"ack', b'": 2}\n'), b'{"ack": 3}\n'])
    with server, open_actuator(spec, ["a"]) as actuator:
        actuator.send(0.0, 0, [1.0])  # the answer ends with the start of a late second ack
        actuator.send(0.05, 1, [2.0])  # that ack's end, an empty line, then its own
        actuator.send(0.1, 2, [3.0])  # its answer in two pieces
    assert actuator.zeroed and actuator.sent == 4
    assert [json.loads(g)["seq"] for g in got] == [0, 1, 2, 3]
