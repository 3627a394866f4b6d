"""Every way out of ``swarm steer`` is clean, run many times in real subprocesses (issue 29).

A bad input, Ctrl-C, SIGTERM and SIGHUP, each while the kernels compile (a fresh, empty
NUMBA_CACHE_DIR: the compile takes seconds), while a flow is solved (a fresh SWARM_CACHE_DIR
and the FEM solve) and while a headless trial writes its log: the documented exit code (2, 130,
143, 129), no traceback, no death by a signal (no core dump), no process of the run left behind
(the compile's helper process), and the log closed cleanly. A process that finalised under the
warm-up's compile died of SIGSEGV or SIGABRT after its last line in a few runs of a hundred,
so each case runs several times, a few at once; ``SWARM_EXIT_REPEATS=N`` runs each N times
(a stress run by hand). The cause of those crashes shows in every run, not one in tens: each
run fails whose interpreter finalised while the warm-up still compiled (``assert_clean``).
The children reset SIGINT to Python's handler and SIGHUP to its default themselves, as a
terminal would have them: a non-interactive shell starts its background jobs with SIGINT
ignored, and nohup ignores SIGHUP (which swarm then leaves ignored, as it should).
"""

from __future__ import annotations

import concurrent.futures
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from swarmcli.replay.check import check_log

REPEATS = int(os.environ.get("SWARM_EXIT_REPEATS", "0"))  # 0: each test's own default
AT_ONCE = 3  # runs at the same time
TIMEOUT_S = 120.0
HELPER = "<the compile's helper process>"  # a trigger: see run_swarm
WARMUP_THREAD = "swarm-compile"  # session.warm.KernelWarmup's thread

# The entry point as the console script runs it; once it returns (no warm-up running, so the
# interpreter finalises as usual) the threads still alive are printed last on stdout.
CHILD = ("import signal, sys, threading\n"
         "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
         "signal.signal(signal.SIGHUP, signal.SIG_DFL)\n"
         "from swarmcli.cli.app import main\n"
         "try:\n"
         "    main(sys.argv[1:])\n"
         "finally:\n"
         "    print('threads:', ','.join(sorted(t.name for t in threading.enumerate())),\n"
         "          flush=True)\n")


def repeats(default: int) -> int:
    return REPEATS or default


def _env(tmp: Path, numba: Path | None) -> dict[str, str]:
    env = dict(os.environ)
    env.pop("SWARM_USB_BACKEND", None)
    env["SWARM_CACHE_DIR"] = str(tmp / "flows")
    if numba is not None:
        env["NUMBA_CACHE_DIR"] = str(numba)
    return env


def _left_in_group(pgid: int, grace_s: float = 3.0) -> list[str]:
    """The processes of a process group still running (zombies aside) after a grace time."""
    if not Path("/proc/self/stat").exists():
        return []
    deadline = time.monotonic() + grace_s
    while True:
        left = []
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue
            if fields[0] != "Z" and int(fields[2]) == pgid:
                left.append(stat.parent.name)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.05)


def _has_child(pid: int) -> bool:
    """Whether a process has a child process (the kernel compile's helper)."""
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                return True
        except (OSError, IndexError, ValueError):
            continue
    return False


def run_swarm(args: list[str], env: dict[str, str], cwd: Path, *, trigger: str | None = None,
              delay_s: tuple[float, float] = (0.0, 0.0), send: int | None = None) -> dict:
    """One run in its own process group; with ``send``: the signal, ``delay_s`` (a random time
    in that range) after the first stderr line holding ``trigger``, or with ``trigger=HELPER``
    once the run has started a child process (the compile's helper: the warm-up compiles; at
    most 30 s). Returns its exit code, stdout, stderr and the processes of the group left
    behind."""
    proc = subprocess.Popen([sys.executable, "-c", CHILD, *args], cwd=cwd, env=env,
                            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    seen = threading.Event()
    err: list[str] = []
    out: list[str] = []

    def read_err() -> None:
        for line in proc.stderr:
            err.append(line)
            if trigger is None or trigger in line:
                seen.set()
        seen.set()  # the stream has ended

    readers = [threading.Thread(target=read_err),
               threading.Thread(target=lambda: out.extend(proc.stdout))]
    for t in readers:
        t.start()
    sent = False
    if send is not None:
        if trigger == HELPER:
            deadline = time.monotonic() + 30.0
            while (not _has_child(proc.pid) and proc.poll() is None
                   and time.monotonic() < deadline):
                time.sleep(0.02)
        elif trigger is not None:
            seen.wait(TIMEOUT_S)
        time.sleep(random.uniform(*delay_s))
        if proc.poll() is None:
            proc.send_signal(send)
            sent = True
    try:
        code = proc.wait(TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        code = proc.wait()
    for t in readers:
        t.join()
    return {"code": code, "stdout": "".join(out), "stderr": "".join(err), "sent": sent,
            "left": _left_in_group(proc.pid)}


def run_many(n: int, one) -> list[dict]:
    with concurrent.futures.ThreadPoolExecutor(AT_ONCE) as pool:
        return list(pool.map(lambda _: one(), range(n)))


def _shown(r: dict) -> str:
    return f"exit {r['code']}; stderr: {r['stderr'][-600:]!r}"


def assert_clean(results: list[dict], code: int) -> None:
    """Each run ended by its own exit with ``code`` (none killed by a signal), without a
    traceback, leaving no process behind."""
    wrong = [r for r in results if r["code"] != code]
    assert not wrong, f"{len(wrong)} of {len(results)} runs: {_shown(wrong[0])}"
    traced = [r for r in results if "Traceback" in r["stderr"]]
    assert not traced, _shown(traced[0])
    stray = [r for r in results if r["left"]]
    assert not stray, f"{len(stray)} runs left processes {stray[0]['left']} behind"
    # The crash itself came in a few runs of a hundred; its cause shows in every run: the
    # interpreter finalised (CHILD's last line printed) with the warm-up still compiling.
    unsafe = [r for r in results if WARMUP_THREAD in _threads_at_exit(r)]
    assert not unsafe, (f"{len(unsafe)} of {len(results)} runs finalised the interpreter "
                        f"while the kernel warm-up ran: {_shown(unsafe[0])}")


def _threads_at_exit(r: dict) -> list[str]:
    """The threads alive when the entry point returned, as CHILD printed them; none where the
    process left at once (``warm.exit_now``), never finalising."""
    last = [ln for ln in r["stdout"].splitlines() if ln.startswith("threads: ")]
    return last[-1].removeprefix("threads: ").split(",") if last else []


# -- bad inputs: one line, exit 2, and no compile started ------------------------------------


def _narrow_network(tmp: Path) -> Path:
    path = tmp / "narrow.json"
    path.write_text(
        '{"format": "swarm-network", "version": 1, "name": "narrow", "units": "mm", '
        '"nodes": {"in": [0, 0], "out": [5, 0]}, '
        '"vessels": [{"from": "in", "to": "out", "width": 0.05}], '
        '"inlet": "in", "outlets": ["out"], "goal": "out", '
        '"start_regions": {"clump": {"center": [1, 0], "size": 0.02}}}')
    return path


def _field_with_a_broken_network(tmp: Path) -> Path:
    """A flow-field file whose copy of its network is not JSON."""
    from swarmcli.session import flowstore
    from swarmcli.session.settings import resolve
    from swarmcli.session.setup import prepare_flow

    raster, flow, _ = prepare_flow(resolve({"network": "straight", "flow_model": "poiseuille"}))
    good = tmp / "good.npz"
    flowstore.save_field(good, flow, raster.network)
    with np.load(good, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["network_text"] = np.array("{this is not json")
    bad = tmp / "broken-network.npz"
    np.savez(bad, **arrays)
    return bad


BAD = {
    "goal nosuchoutlet": ["--goal", "nosuchoutlet"],
    "goal empty": ["--goal", ""],
    "goal in": ["--goal", "in"],
    "start empty": ["--start", ""],
    "field network not JSON": ["--flow-field", "{field}"],
    "network too narrow": ["--network", "{narrow}"],
}


@pytest.mark.parametrize("mode", [[], ["--headless"]], ids=["live", "headless"])
@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_input_is_one_line_and_exit_2_before_any_compile(case, mode, tmp_path):
    paths = {"field": str(_field_with_a_broken_network(tmp_path)) if "field" in case else "",
             "narrow": str(_narrow_network(tmp_path))}
    args = ["steer", *mode, "--no-log", "--duration", "1",
            *(a.format(**paths) for a in BAD[case])]
    env = _env(tmp_path, tmp_path / "numba")  # empty: a warm-up started would compile
    results = run_many(repeats(2), lambda: run_swarm(args, env, tmp_path))
    assert_clean(results, 2)
    for r in results:
        lines = r["stderr"].splitlines()
        assert len(lines) == 1 and lines[0].startswith("swarm: error: "), _shown(r)
        # the entry point returned normally: no warm-up thread was ever started
        assert r["stdout"].splitlines()[-1] == "threads: MainThread", r["stdout"][-300:]


def test_keyboard_without_a_terminal_is_exit_2_before_any_compile(tmp_path):
    r = run_swarm(["steer", "--input", "keyboard", "--no-log"], _env(tmp_path, tmp_path / "nb"),
                  tmp_path)
    assert_clean([r], 2)
    lines = r["stderr"].splitlines()
    assert len(lines) == 1 and "keyboard input needs a terminal" in lines[0], _shown(r)
    assert r["stdout"].splitlines()[-1] == "threads: MainThread"


# -- signals ----------------------------------------------------------------------------------

SIGNALS = {"SIGINT": (signal.SIGINT, 130), "SIGTERM": (signal.SIGTERM, 143),
           "SIGHUP": (signal.SIGHUP, 129)}
LIVE = ["steer", "--input", "none", "--no-log", "--trials", "1", "--duration", "2",
        "--particles", "50"]
INPUT_LINE = "swarm: input none"  # live: printed once the warm-up has started


@pytest.mark.parametrize("name", list(SIGNALS))
def test_a_signal_while_the_kernels_compile_exits_cleanly(name, tmp_path):
    signum, code = SIGNALS[name]
    live = [*LIVE, "--flow-model", "poiseuille"]
    headless = ["steer", "--headless", "--no-log", "--flow-model", "poiseuille"]

    def one(args, trigger, delay):
        def run():  # a fresh, empty numba cache: the warm-up compiles for seconds
            numba = tmp_path / f"nb-{random.getrandbits(64):x}"
            try:
                return run_swarm(args, _env(tmp_path, numba), tmp_path, trigger=trigger,
                                 delay_s=delay, send=signum)
            finally:
                shutil.rmtree(numba, ignore_errors=True)
        return run

    n = repeats(4)
    results = (run_many(n, one(live, INPUT_LINE, (0.0, 1.5)))
               + run_many(n // 2, one(headless, HELPER, (0.0, 1.0))))
    assert all(r["sent"] for r in results)
    assert_clean(results, code)


@pytest.mark.parametrize("name", list(SIGNALS))
def test_a_signal_while_a_flow_is_solved_exits_cleanly(name, tmp_path):
    signum, code = SIGNALS[name]

    def run():  # each run its own empty flow cache: the FEM solve runs
        own = tmp_path / f"run-{random.getrandbits(64):x}"
        own.mkdir()
        args = [*LIVE, "--flow-model", "navier-stokes"]
        return run_swarm(args, _env(own, None), own, trigger=INPUT_LINE, delay_s=(0.2, 1.0),
                         send=signum)

    results = run_many(repeats(3), run)
    assert all(r["sent"] for r in results)
    assert_clean(results, code)


@pytest.mark.parametrize("name", list(SIGNALS))
def test_a_signal_while_a_log_is_written_exits_cleanly_and_closes_it(name, tmp_path):
    signum, code = SIGNALS[name]

    def run():
        log = tmp_path / f"s-{random.getrandbits(64):x}.h5"
        args = ["steer", "--headless", "--real-time", "--flow-model", "poiseuille",
                "--duration", "30", "--particles", "200", "--log", str(log)]
        r = run_swarm(args, _env(tmp_path, None), tmp_path, trigger="swarm: logging to",
                      delay_s=(0.0, 1.0), send=signum)
        r["log"] = log
        return r

    results = run_many(repeats(3), run)
    assert all(r["sent"] for r in results)
    assert_clean(results, code)
    for r in results:
        checked = check_log(r["log"])
        assert checked.ok and checked.state == "closed", checked.text()


# -- a lost Falcon ----------------------------------------------------------------------------

UNPLUGGING = """
from swarmcli.device.falcon import fake
from swarmcli.device.falcon.input import mock_buttons, mock_trajectory

def unplugging():  # the cable pulled 0.2 s after the device opened: mostly while the kernels
    # compile (on a busy machine the loss may come once they are compiled)
    return fake.get_backend(firmware_running=True, trajectory=mock_trajectory,
                            buttons=mock_buttons, homing_after=50, unplug_after=200)
"""


@pytest.mark.slow  # about 17 s: each run waits for the device's loss
def test_a_falcon_lost_while_the_kernels_compile_is_exit_3(tmp_path):
    (tmp_path / "outside_backends.py").write_text(UNPLUGGING)

    def run():
        own = tmp_path / f"run-{random.getrandbits(64):x}"
        own.mkdir()
        env = _env(own, own / "numba")  # empty: the warm-up compiles for seconds
        env.pop("SWARM_FALCON_FIRMWARE", None)
        env["PYTHONPATH"] = os.pathsep.join([str(tmp_path), env.get("PYTHONPATH", "")])
        env["SWARM_USB_BACKEND"] = "outside_backends:unplugging"
        # no log: a logged session builds its first trial, and waits for the compile, first
        return run_swarm(["steer", "--input", "falcon", "--particles", "50", "--duration", "10",
                          "--flow-model", "poiseuille", "--no-log"], env, own)

    results = run_many(repeats(2), run)
    assert_clean(results, 3)
    for r in results:
        errors = [ln for ln in r["stderr"].splitlines() if ln.startswith("swarm: error: ")]
        assert len(errors) == 1 and "Falcon lost" in errors[0], _shown(r)
