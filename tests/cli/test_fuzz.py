"""The command-line fuzz of issue 29: every case of tests/cli/fuzz_cases.py, run as swarm runs.

Each case ends with one of its exit codes, prints no traceback, gives at most one
``swarm: error:`` line (and nothing else on stderr when it ends with 2, bad input), is not
killed by a signal, does not hang, leaves no process behind and changes none of its input
files.

Spawning ``swarm`` costs most of a second of imports, too much for a thousand cases on two
cores, so a fork server runs them: a helper process (one per test worker) imports the app and
the heavy modules once, without starting a thread or compiling a kernel, and forks a child per
case, which points fd 0 at /dev/null and fd 1 and 2 at files, runs ``swarmcli.cli.app.main``,
then does what the interpreter does at exit (joins the threads that are not daemons, runs the
atexit functions, flushes) and leaves by ``os._exit`` with the code (the server builds the
app's click commands once and freezes its objects out of the collector's reach before it
forks, so that a child spends its time on the case). The server waits with a
timeout, kills the child's process group on a hang and reports the status. A crash at the
interpreter's real exit (a kernel thread still inside numba) does not show in a forked child,
so about twenty cases also run as real subprocesses of ``python -m swarmcli``.
"""

from __future__ import annotations

import hashlib
import json
import os
import select
import signal
import stat
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import pytest

from tests.cli import fuzz_cases

ROOT = Path(__file__).resolve().parents[2]
TIMEOUT_S = float(os.environ.get("SWARM_FUZZ_TIMEOUT", "20"))
CHUNK = 25
CASES = fuzz_cases.cases()
SUBPROCESS_CASES = fuzz_cases.subprocess_cases()
SUBPROCESS_CHUNK = 5

# what the server imports before it forks: the app, every module of swarmcli and the heavy
# libraries the commands import when they run (none of them starts a thread on import)
PRELOAD = ("numpy", "scipy.sparse.linalg", "scipy.optimize", "h5py", "numba", "skfem",
           "matplotlib", "matplotlib.pyplot", "PIL.Image", "skimage.morphology", "svgelements",
           "ezdxf", "networkx", "SALib",
           # typer imports these when it parses a command line
           "pydantic", "pydantic.plugin._loader", "annotated_types", "typer._adapters",
           "typer._click.decorators")


# -- the fork server (runs in its own process) --------------------------------------------

def _preload() -> None:
    import importlib
    import pkgutil

    os.environ.setdefault("MPLBACKEND", "Agg")
    import swarmcli
    import swarmcli.cli.app  # noqa: F401

    for info in pkgutil.walk_packages(swarmcli.__path__, "swarmcli."):
        if info.name.endswith("__main__") or "cuda" in info.name:
            continue
        try:
            importlib.import_module(info.name)
        except Exception:  # an optional extra not installed: the command will say so
            pass
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except Exception:
            pass
    # numba's CPU target with its typing and lowering registries, as the first call of a
    # cached kernel sets them up (half a second of imports a case would pay again); no thread
    from numba.core.registry import cpu_target

    cpu_target.typing_context.refresh()
    cpu_target.target_context.refresh()


def _build_commands_once() -> None:
    """Build the app's click commands here, once: typer builds them from the functions'
    signatures on every call of the app (a third of a trivial case's time), and each forked
    child runs the app once, on its own copy of what the server built."""
    import typer.main

    from swarmcli.cli.app import app

    real, built = typer.main.get_command, {}

    def get_command(typer_instance):
        if id(typer_instance) not in built:
            built[id(typer_instance)] = (typer_instance, real(typer_instance))
        return built[id(typer_instance)][1]

    typer.main.get_command = get_command
    get_command(app)


def _exit_code(value) -> int:
    if value is None:
        return 0
    if isinstance(value, int):
        return value & 0xFF
    print(value, file=sys.stderr)
    return 1


def _child(argv: list[str], cwd: str, stdout: str, stderr: str, reply_fd: int) -> None:
    """In the forked child: run swarm and leave as the interpreter would; never returns."""
    import atexit
    import resource
    import threading
    import traceback

    code = 1
    try:
        os.close(reply_fd)
        null = os.open(os.devnull, os.O_RDONLY)
        out = os.open(stdout, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        err = os.open(stderr, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        for fd, target in ((null, 0), (out, 1), (err, 2)):
            os.dup2(fd, target)
            os.close(fd)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115  (not the server's buffer)
        os.chdir(cwd)
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
        resource.setrlimit(resource.RLIMIT_AS, (8 << 30, 8 << 30))
        sys.argv = ["swarm", *argv]
        from swarmcli.cli.app import main

        try:
            main(argv)
            code = 0
        except SystemExit as e:
            code = _exit_code(e.code)
        except BaseException:
            traceback.print_exc()
            code = 1
        for thread in threading.enumerate():  # the interpreter joins these before it exits
            if thread is not threading.main_thread() and not thread.daemon:
                thread.join()
        atexit._run_exitfuncs()
    except BaseException:
        try:
            traceback.print_exc()
        except BaseException:
            pass
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except BaseException:
                code = 120  # what python does when it cannot flush stdout at exit
        os._exit(code)


def _wait(pid: int, timeout_s: float) -> int | None:
    """The wait status of pid, or None when it has not ended in timeout_s."""
    deadline = time.monotonic() + timeout_s
    try:
        fd = os.pidfd_open(pid)
    except (AttributeError, OSError):
        fd = None
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                return status
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if fd is not None:
                select.select([fd], [], [], left)
            else:
                time.sleep(min(left, 0.005))
    finally:
        if fd is not None:
            os.close(fd)


def _strays(pgid: int, grace_s: float = 1.0) -> bool:
    """Whether processes of the group outlive its leader (after a grace); kills them."""
    deadline = time.monotonic() + grace_s
    while True:
        try:
            os.killpg(pgid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        if time.monotonic() > deadline:
            try:
                os.killpg(pgid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            return True
        time.sleep(0.02)


def _fork_run(req: dict, reply_fd: int) -> dict:
    sys.stdout.flush()
    sys.stderr.flush()
    start = time.monotonic()
    pid = os.fork()
    if pid == 0:
        _child(req["argv"], req["cwd"], req["stdout"], req["stderr"], reply_fd)
    try:
        os.setpgid(pid, pid)
    except OSError:
        pass  # the child has set it, or already left
    status = _wait(pid, req["timeout"])
    if status is None:
        try:
            os.killpg(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
        return {"kind": "timeout", "seconds": time.monotonic() - start}
    stray = _strays(pid)
    seconds = time.monotonic() - start
    if os.WIFSIGNALED(status):
        return {"kind": "signal", "signal": os.WTERMSIG(status), "seconds": seconds,
                "stray": stray}
    return {"kind": "exit", "code": os.WEXITSTATUS(status), "seconds": seconds, "stray": stray}


def serve() -> None:
    """The server's loop: one JSON request a line on stdin, one JSON reply a line on fd 1."""
    import gc
    import threading

    reply_fd = os.dup(1)
    _preload()
    _build_commands_once()
    # what the preload made is never collected: a child's collector then leaves those pages
    # alone, so that fewer of them are copied after each fork (its CPU time is mostly that)
    gc.collect()
    gc.freeze()
    threads = [t.name for t in threading.enumerate() if t is not threading.main_thread()]

    def reply(obj: dict) -> None:
        os.write(reply_fd, (json.dumps(obj) + "\n").encode())

    reply({"ready": os.getpid(), "threads": threads})
    for line in sys.stdin.buffer:
        reply(_fork_run(json.loads(line), reply_fd))


class ForkServer:
    def __init__(self, env: dict[str, str]):
        self.proc = subprocess.Popen(
            [sys.executable, "-c", "from tests.cli.test_fuzz import serve; serve()"],
            cwd=ROOT, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        hello = json.loads(self.proc.stdout.readline() or b"{}")
        assert "ready" in hello, "the fork server did not start"
        assert not hello["threads"], f"the fork server has threads before forking: {hello}"

    def run(self, argv, cwd: Path, timeout_s: float = TIMEOUT_S) -> tuple[dict, str, str]:
        out, err = cwd.parent / f"{cwd.name}.out", cwd.parent / f"{cwd.name}.err"
        request = {"argv": list(argv), "cwd": str(cwd), "stdout": str(out), "stderr": str(err),
                   "timeout": timeout_s}
        self.proc.stdin.write((json.dumps(request) + "\n").encode())
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        assert line, "the fork server died"
        return (json.loads(line), out.read_text(errors="replace"),
                err.read_text(errors="replace"))

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait(timeout=30)


def _env(numba_dir: Path | None = None) -> dict[str, str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "COLUMNS": "100", "PYTHONPATH": str(ROOT)}
    env.pop("PYTEST_XDIST_WORKER", None)
    env.pop("PYTEST_CURRENT_TEST", None)
    return env


@pytest.fixture(scope="session")
def fork_server(flow_cache):
    server = ForkServer(_env())
    yield server
    server.close()


@pytest.fixture(scope="session")
def fixtures(fork_server, tmp_path_factory) -> Path:
    """The master copies of the fixtures, made once per worker."""
    master = tmp_path_factory.mktemp("fuzz-fixtures")

    def swarm(argv, cwd) -> int:
        result, _, err = fork_server.run(argv, Path(cwd), timeout_s=120)
        assert result["kind"] == "exit", (argv, result, err)
        return result["code"]

    made = fuzz_cases.build(master, swarm)
    assert made == CASES
    missing = [n for n in fuzz_cases.FIXTURES if not os.path.lexists(master / n)]
    assert not missing, f"fixtures not made: {missing}"
    return master


# -- the checks ---------------------------------------------------------------------------

def digest(path: Path) -> str:
    """What a fixture is, without opening a FIFO or following a link."""
    try:
        mode = os.lstat(path).st_mode
    except FileNotFoundError:
        return "missing"
    if stat.S_ISLNK(mode):
        return f"link to {os.readlink(path)}"
    if stat.S_ISFIFO(mode):
        return "fifo"
    if stat.S_ISDIR(mode):
        inside = sorted(os.listdir(path))
        return "dir " + hashlib.sha256(json.dumps(
            [[n, digest(path / n)] for n in inside]).encode()).hexdigest()
    if stat.S_ISREG(mode):
        return "file " + hashlib.sha256(path.read_bytes()).hexdigest()
    return f"mode {mode:o}"


def problems(case: fuzz_cases.Case, result: dict, stderr: str, before: dict,
             after: dict) -> list[tuple[str, str]]:
    """(kind, detail) for each promise the case broke."""
    found = []
    kind = result["kind"]
    if kind == "timeout":
        found.append(("hang", f"no exit in {TIMEOUT_S:g} s"))
    elif kind == "signal":
        name = signal.Signals(result["signal"]).name
        found.append(("signal", f"killed by {name}"))
    elif result["code"] not in case.codes:
        found.append(("exit code", f"exit {result['code']}, allowed {sorted(case.codes)}"))
    if "Traceback" in stderr:
        found.append(("traceback", _tail(stderr)))
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("swarm: error:")]
    if kind == "exit" and result["code"] == 2 and (len(lines) != 1 or len(errors) != 1):
        found.append(("not one error line", _tail(stderr)))
    elif len(errors) > 1:
        found.append(("not one error line", _tail(stderr)))
    if result.get("stray"):
        found.append(("processes left running", ""))
    changed = [n for n in before if before[n] != after[n]]
    if changed:
        found.append(("input changed", ", ".join(changed)))
    return found


def _tail(text: str, lines: int = 4) -> str:
    kept = text.strip().splitlines()[-lines:]
    return " | ".join(ln[:160] for ln in kept)


def _shown(result: dict) -> str:
    if result["kind"] == "exit":
        return f"exit {result['code']} in {result['seconds']:.1f} s"
    return result["kind"]


def run_cases(selected, master: Path, base: Path, runner) -> None:
    failures: dict[str, list[str]] = defaultdict(list)
    for i, case in enumerate(selected):
        folder = base / f"case{i:03d}"
        fuzz_cases.materialise(master, case.inputs, folder)
        before = {n: digest(folder / n) for n in case.inputs}
        result, _, err = runner(case.argv, folder)
        after = {n: digest(folder / n) for n in case.inputs}
        for kind, detail in problems(case, result, err, before, after):
            failures[kind].append(f"  {case.label}\n      {_shown(result)}: {detail}")
    if failures:
        report = [f"{sum(map(len, failures.values()))} broken promises:"]
        for kind, items in sorted(failures.items()):
            report.append(f"{kind} ({len(items)}):")
            report.extend(items)
        pytest.fail("\n".join(report), pytrace=False)


def test_the_table_covers_every_command():
    """Every command and subcommand of swarm --help has cases, and there are hundreds."""
    import typer.main

    from swarmcli.cli.app import app

    group = typer.main.get_command(app)
    commands = set()
    for name, command in group.commands.items():
        subs = getattr(command, "commands", None)
        commands |= {(name, s) for s in subs} if subs else {(name,)}
    covered = {c.argv[:2] if c.argv[0] in ("flow", "network", "device", "rig", "study")
               else c.argv[:1]
               for c in CASES}
    assert commands - covered == set()
    assert len(CASES) >= 400
    assert len(issue_notes := [c for c in CASES if "issue 29" in c.note]) >= 37, issue_notes


@pytest.mark.parametrize("chunk", range(0, len(CASES), CHUNK),
                         ids=lambda start: f"cases{start}-{min(start + CHUNK, len(CASES)) - 1}")
def test_fuzz(chunk, fork_server, fixtures, tmp_path):
    run_cases(CASES[chunk:chunk + CHUNK], fixtures, tmp_path, fork_server.run)


def _subprocess_run(argv, cwd: Path) -> tuple[dict, str, str]:
    start = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "swarmcli", *map(os.fsencode, argv)],
                            cwd=cwd, env=_env(), stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        return {"kind": "timeout"}, "", ""
    seconds = time.monotonic() - start
    stray = _strays(proc.pid)
    if proc.returncode < 0:
        result = {"kind": "signal", "signal": -proc.returncode, "seconds": seconds}
    else:
        result = {"kind": "exit", "code": proc.returncode, "seconds": seconds, "stray": stray}
    return result, out.decode(errors="replace"), err.decode(errors="replace")


@pytest.mark.parametrize("chunk", range(0, len(SUBPROCESS_CASES), SUBPROCESS_CHUNK),
                         ids=lambda start: f"subprocess{start}")
def test_fuzz_in_subprocesses(chunk, fixtures, tmp_path):
    run_cases(SUBPROCESS_CASES[chunk:chunk + SUBPROCESS_CHUNK], fixtures, tmp_path,
              _subprocess_run)
