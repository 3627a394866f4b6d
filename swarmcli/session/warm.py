"""The simulation kernels compiled before a trial, visibly: in the background, or with one line.

numba compiles the kernels on their first call, once per machine (then they load from its
cache in a fraction of a second). Left to the first major step, that compile would freeze the
live view at "waiting" and count as the first trial's wall time. So every session compiles
them first: ``KernelWarmup`` runs ``core.compile.warm_kernels`` in a background thread as
soon as a session opens (the live loop shows it and starts the trial the moment it is done;
a headless trial and a sweep start it before they prepare the flow field), and ``announce``
waits for it, saying so on stderr whenever the run waited for a compile rather than a cache
load: also when the compile ended before ``announce`` was asked, while the setup was still
running (numba compiles under one lock per process, so the setup's own kernels waited for it).

A process never finalises under a warm-up that is still running. A compile cannot be stopped
from outside its thread, and a daemon thread inside numba and LLVM while the interpreter
finalises (its atexit handlers, LLVM's static destructors) crashed the process after its last
line had been printed: SIGSEGV or SIGABRT ("corrupted double-linked list") in a few runs in a
hundred of a bad input, Ctrl-C or SIGTERM during the compile or the cache load. Joining it
instead would hold a one-line error for the seconds a compile takes. So the entry point
(``cli.app.main``) ends the process with ``exit_now`` whenever ``warming()``: by then every
``finally`` and ``with`` block of the command has run (the log is closed, the terminal and the
Falcon are given back, the force is zero) and the error line has been printed; ``exit_now``
kills the compile's helper process, flushes stdout and stderr and calls ``os._exit`` with the
command's exit code, skipping only the interpreter's finalisation. Where no warm-up runs (it
ended, or none was started) the process exits as usual. The cheap checks of a trial's inputs
(``setup.check_trial``) come before a warm-up starts, so that a bad network, goal, start, field
file or grid starts none. A signal that comes while the main thread itself is inside numba
(the setup's own kernels, waiting for the warm-up's compile) is put off until it is out, or
ends the process at once (``swarmcli.signals``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, NoReturn

from swarmcli.session.settings import TrialSettings

# A warm-up still running after this long is a compile, not a load from numba's cache
# (loading every kernel takes 0.4-0.6 s in a new process on the 2-core machine, under load).
COMPILING_AFTER_S = 1.0
COMPILE_LINE = "swarm: compiling the simulation kernels (first run only)..."


def needs(settings: TrialSettings, guide: bool = False) -> dict[str, Any]:
    """What ``warm_kernels`` must compile for trials of these settings (``guide``: a Falcon's
    guide force, which runs the default autopilot)."""
    from swarmcli.core.engine.swarm import SORT_MIN_PARTICLES
    from swarmcli.session.settings import is_3d

    if is_3d(settings):  # the 3-D minor loop alone (core.compile._tube_steps)
        return {"backend": settings.backend, "autopilot": False, "sort": False,
                "plane": False, "tubes": True}
    autopilot = settings.input.startswith("autopilot") or guide
    out: dict[str, Any] = {"backend": settings.backend, "autopilot": autopilot,
                           "sort": settings.params.particles >= SORT_MIN_PARTICLES}
    if settings.rig is not None and not settings.rig.ideal:  # the minor loop under its coils
        out["rig"] = True
    return out


_warmed: dict[tuple, Any] = {}  # options -> report: this process has these kernels already
_warming = threading.Lock()


def _warm_kernels(**kw: Any) -> Any:
    """``warm_kernels``, once per process and set of options (later sessions of the same
    process, such as tests, find them compiled and report nothing done)."""
    from dataclasses import replace

    from swarmcli.core.compile import warm_kernels

    key = tuple(sorted(kw.items()))
    with _warming:
        if key in _warmed:
            return replace(_warmed[key], seconds=0.0, compiled=0, loaded=0,
                           helper_process=False)
        _warmed[key] = report = warm_kernels(**kw)
    return report


def warm_once(settings: TrialSettings) -> Any:
    """The kernels of these trials compiled or loaded in this process, without a word (a sweep
    worker before its first trial, so that no trial's wall time holds it)."""
    return _warm_kernels(**needs(settings))


def load_cached_kernels() -> bool:
    """In a new worker process: the kernels of an autopilot trial loaded now, if numba's cache
    holds them (a cold cache is left to the first job, which comes once the parent has
    compiled them: two processes compiling the same kernels would only slow each other).
    Returns whether they were loaded."""
    from swarmcli.core.compile import kernels_look_cached

    if not kernels_look_cached():
        return False
    _warm_kernels(backend="cpu", autopilot=True, sort=False)
    return True


def cache_looks_cold(plane: bool = True, tubes: bool = False) -> bool:
    """Whether numba would compile the kernels now rather than load them (its cache lacks the
    2-D minor loop, or with ``tubes`` the 3-D one: ``core.compile.kernels_look_cached``);
    False where numba compiles nothing (NUMBA_DISABLE_JIT)."""
    from numba.core import config

    if config.DISABLE_JIT:
        return False
    from swarmcli.core.compile import kernels_look_cached

    return ((plane and not kernels_look_cached()) or
            (tubes and not kernels_look_cached(tubes=True)))


_running: set[KernelWarmup] = set()  # warm-ups whose thread has not finished


def warming() -> bool:
    """Whether a warm-up of this process is still running (its thread inside numba)."""
    return any(job._thread.is_alive() for job in list(_running))


def exit_now(code: int) -> NoReturn:
    """End the process with ``code`` at once, without the interpreter's finalisation, which is
    unsafe under a running compile (see the module's docstring): the compile's helper process
    killed, stdout and stderr flushed, then ``os._exit`` (``signals.exit_now``). For the entry
    point, once the command has unwound; nothing of the command's is left to run."""
    from swarmcli.signals import exit_now as end

    end(code)


class KernelWarmup:
    """``warm_kernels`` in a daemon thread, started on creation; ask ``done`` and ``wait``
    (``warming()``: whether any is still running)."""

    def __init__(self, settings: TrialSettings | list[TrialSettings], *, guide: bool = False,
                 warm: Callable[..., Any] = _warm_kernels,
                 clock: Callable[[], float] = time.monotonic,
                 cold: Callable[..., bool] = cache_looks_cold):
        """``settings``: of the trials to come (several: what any of them needs); ``cold``:
        asked first in the thread, with the options' ``plane`` and ``tubes``, whether the
        kernels are to be compiled (``cold``)."""
        self._clock = clock
        self._warm = warm
        self._cold = cold
        self.cold = False  # the cache lacked the kernels when the warm-up started
        every = [needs(s, guide) for s in (settings if isinstance(settings, list) else
                                            [settings])]
        self._options = {"backend": every[0]["backend"],
                         "autopilot": any(o["autopilot"] for o in every),
                         "sort": any(o["sort"] for o in every)}
        if any(o.get("rig") for o in every):
            self._options["rig"] = True
        if any(o.get("tubes") for o in every):  # a 3-D trial among them
            self._options["tubes"] = True
        if not any(o.get("plane", True) for o in every):  # 3-D trials only
            self._options["plane"] = False
        self.started_s = clock()
        self.finished_s: float | None = None
        self.report: Any = None
        self._error: BaseException | None = None
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._run, name="swarm-compile", daemon=True)
        _running.add(self)
        self._thread.start()

    def _run(self) -> None:
        try:
            self.cold = self._cold(plane=self._options.get("plane", True),
                                   tubes=self._options.get("tubes", False))
            self.report = self._warm(**self._options)
        except BaseException as e:  # re-raised in the thread that waits
            self._error = e
        finally:
            self.finished_s = self._clock()
            _running.discard(self)
            self._done.set()

    def done(self) -> bool:
        """Finished (or failed: ``wait`` raises the error)."""
        return self._done.is_set()

    @property
    def elapsed_s(self) -> float:
        end = self.finished_s if self.finished_s is not None else self._clock()
        return end - self.started_s

    @property
    def compiling(self) -> bool:
        """Still running past the time a cache load takes: the view says it compiles."""
        return not self.done() and self.elapsed_s >= COMPILING_AFTER_S

    def wait(self, timeout_s: float | None = None) -> Any:
        """The report once done (None if ``timeout_s`` passes first); raises its error."""
        if not self._done.wait(timeout_s):
            return None
        if self._error is not None:
            raise self._error
        return self.report


def announce(job: KernelWarmup, write: Callable[[str], None] | None = None, *,
             terminal: bool = False) -> Any:
    """Wait for a warm-up, telling the operator, in one line, whenever the run waited for a
    compile: kernels were compiled in this process while the run was set up, or the cache
    lacked them when it started (``job.cold``), however early the warm-up ended. ``write``
    gets the text (the caller's stderr). On a terminal a warm-up still running once a cache
    load would be over starts the line at once, and it ends with the time taken; otherwise
    the whole line is written at the end. Returns the ``CompileReport``."""
    report = job.wait(max(0.0, COMPILING_AFTER_S - job.elapsed_s))
    started = False  # the line's start is written already
    if report is None:
        if write is not None and terminal:
            write(COMPILE_LINE)
            started = True
        report = job.wait()
    if write is None:
        return report
    compiled = report.compiled > 0 or job.cold
    if started or compiled:
        took = (f" {job.elapsed_s:.1f} s\n" if compiled else
                f" none needed, loaded from the cache in {job.elapsed_s:.1f} s\n")
        write(took if started else COMPILE_LINE + took)
    return report
