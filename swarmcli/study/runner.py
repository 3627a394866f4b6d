"""``swarm study run``: one participant's sequence, trial by trial, resumable.

Each trial runs as ``swarm steer`` runs one (``session.steering.run_live`` in the live view
with the real-time loop, or ``session.headless.run_headless``), logged to its own file in
STUDY/participants/ID/. Before a trial starts, ``current.json`` names it; after it ends, its
row joins trials.csv (the whole table written at once) and ``current.json`` goes. So a run
stopped anyhow (Ctrl-C, a crash, SIGKILL, a power cut) resumes where it stopped: the trials in
trials.csv are done, and the one ``current.json`` names is run again as its next attempt,
marked ``repeated`` (its interrupted log stays beside the others).
"""

from __future__ import annotations

import contextlib
import re
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarmcli.errors import InputSpecError, ParameterError
from swarmcli.fileio import temporaries
from swarmcli.study import records as rec
from swarmcli.study.plan import PlannedTrial, blocks, sequence
from swarmcli.study.protocol import Condition, Protocol, load_protocol
from swarmcli.study.records import StudyRecord, now_utc, read_json, write_json
from swarmcli.study.screens import Terminal

PERSON_INPUTS = ("keyboard", "falcon", "mock")  # a person answers the screens


@dataclass
class RunReport:
    participant: str
    folder: Path
    planned: int
    session: int
    rows: list[dict[str, Any]] = field(default_factory=list)  # this session's trials
    repeated: list[int] = field(default_factory=list)  # orders run again after an interruption
    finished: bool = False  # every planned trial is in trials.csv


# a trial runner: (settings, log request, condition) -> (outcome or None if quit, wall s)
TrialRunner = Callable[[Any, Any, Condition], tuple[Any, float]]


def headless_trials(real_time: bool = False, **flow_options) -> TrialRunner:
    from swarmcli.device.scripted import parse_input
    from swarmcli.session.headless import run_headless

    def run(settings, request, condition):
        source = parse_input(settings.input,
                             limit_T_per_m=settings.params.gradient_limit_T_per_m)
        result = run_headless(settings, source, log=request, real_time=real_time,
                              **flow_options)
        return result.outcome, result.wall_s

    return run


def live_trials(say: Callable[[str], None], **flow_options) -> TrialRunner:
    from swarmcli.device.falcon.input import HapticSettings
    from swarmcli.session.steering import run_live

    def run(settings, request, condition):
        t0 = time.perf_counter()
        result = run_live(settings, trials=1, log=request, say=say,
                          haptics=HapticSettings(condition.haptics), **flow_options)
        return (result.outcomes[0] if result.outcomes else None), time.perf_counter() - t0

    return run


def choose_input(protocol: Protocol, given: str | None, headless: bool) -> str | None:
    """The input of the trials; None: the simulated operator (drawn per participant)."""
    spec = given or protocol.input
    kind = spec.partition(":")[0]
    if headless and kind in PERSON_INPUTS:
        if given is not None:
            raise InputSpecError(f"--input {given} needs the live view (leave out --headless); "
                                 "allowed with --headless: autopilot[:NAME], none, "
                                 "constant:GX,GY, script:FILE")
        return None  # the protocol's person is played by the simulated operator
    return spec


class ParticipantRun:
    """One run of ``swarm study run`` for one participant (see the module docstring)."""

    def __init__(self, study: str | Path, participant: str, *, headless: bool = False,
                 input_spec: str | None = None, new_version: bool = False,
                 allow_id: bool = False, run_trial: TrialRunner | None = None,
                 say: Callable[[str], None] = lambda s: print(s, file=sys.stderr),
                 terminal: Callable[[], Terminal] = Terminal,
                 sleep: Callable[[float], None] = time.sleep,
                 markers: Callable[[dict[str, Any]], None] | None = None):
        from swarmcli.session.setup import check_trial

        self.participant = rec.check_participant_id(participant, allow_id)
        self.protocol = protocol = load_protocol(study)
        self.record = StudyRecord(protocol.folder)
        self.version = self.record.check_protocol(protocol, new_version)
        self.spec = choose_input(protocol, input_spec, headless)
        self.person = (not headless and self.spec is not None
                       and self.spec.partition(":")[0] in PERSON_INPUTS)
        if self.person and not sys.stdin.isatty():
            from swarmcli.device.key_source import unavailable

            raise unavailable("for the study's screens needs a terminal (standard input is "
                              "not one)")
        outlets: dict[str, None] = {}
        for c in protocol.conditions:  # a bad network, goal or start: before anything runs
            outlets.update(dict.fromkeys(check_trial(c.settings).network.outlets))
        self.columns = rec.columns(protocol, list(outlets))
        self.run_trial = run_trial or (headless_trials() if headless else live_trials(say))
        self.say, self.terminal, self.sleep = say, terminal, sleep
        self.markers = markers  # --lsl: events on a Lab Streaming Layer outlet (markers.py)
        self.block_started: int | None = None
        self.folder = protocol.folder / "participants" / self.participant
        self.number = self.record.number(self.participant)
        self.plan = sequence(protocol, self.number)
        self.blocks = blocks(self.plan)

    def run(self) -> RunReport:
        folder = self.folder
        folder.mkdir(parents=True, exist_ok=True)
        with _one_run_at_a_time(folder, self.participant):
            self.record.save()
            return self._session()

    def _session(self) -> RunReport:
        folder = self.folder
        for tmp in temporaries(folder):  # what a killed write left: never a whole file
            tmp.unlink(missing_ok=True)
        self.rows = rec.read_rows(folder / rec.TRIALS)
        self.answers = read_json(folder / rec.ANSWERS, {})
        self.info = read_json(folder / rec.PARTICIPANT, None) or {
            "participant": self.participant, "number": self.number, "sessions": []}
        current = read_json(folder / rec.CURRENT, None)
        done = {int(r["order"]) for r in self.rows}
        self.attempts: dict[int, int] = {}
        if current is not None and int(current["order"]) not in done:
            self.attempts[int(current["order"])] = int(current["attempt"])
        report = RunReport(self.participant, folder, len(self.plan),
                           len(self.info["sessions"]) + 1)
        self.report = report
        session = {"session": report.session, "protocol_version": self.version,
                   "started_utc": now_utc(), "ended_utc": None, "trials": 0}
        self.info["sessions"].append(session)
        write_json(folder / rec.PARTICIPANT, self.info)
        self.mark("session_start", session=report.session)
        try:
            self._run(done, current)
        finally:
            session.update(ended_utc=now_utc(), trials=len(report.rows))
            write_json(folder / rec.PARTICIPANT, self.info)
            self.mark("session_end", session=report.session, trials=len(report.rows))
        report.finished = len({int(r["order"]) for r in self.rows}) == len(self.plan)
        return report

    def _run(self, done: set[int], current: dict | None) -> None:
        p = self.protocol
        if not done and current is None and p.instructions.strip():
            self._screen(lambda term: _instructions(term, p.instructions))
        ended_now: set[int] = set()
        for t in self.plan:
            if t.order in done:
                continue
            if t.order > 1 and self.plan[t.order - 2].block != t.block:
                self._block_end(self.plan[t.order - 2].block, ended_now)
            if not self._trial(t):
                return
            done.add(t.order)
            ended_now.add(t.block)
        if self.plan:
            self._block_end(self.plan[-1].block, ended_now)

    def mark(self, event: str, **fields: Any) -> None:
        if self.markers is not None:
            self.markers({"event": event, "participant": self.participant, **fields})

    def _trial(self, t: PlannedTrial) -> bool:
        p, folder = self.protocol, self.folder
        repeated = t.order in self.attempts
        attempt = self.attempts.get(t.order, 0) + 1
        slug = re.sub(r"[^A-Za-z0-9_-]+", "-", t.condition)[:40]
        kind = "practice" if t.practice else f"r{t.repetition}"
        while (log := folder / f"o{t.order:03d}-{slug}-{kind}-a{attempt}.h5").exists():
            attempt += 1
        condition = p.condition(t.condition)
        seed = int(condition.options.get("seed", p.seed + t.order - 1))
        spec = self.spec or self._operator()
        from swarmcli.replay.meta import LogRequest
        from swarmcli.session.settings import resolve

        settings = resolve({**condition.options, "seed": seed, "input": spec})
        label = (f"order {t.order}, block {t.block}, {t.condition}, "
                 f"{'practice ' if t.practice else 'repetition '}{t.repetition}")
        started = now_utc()
        write_json(folder / rec.CURRENT, {"order": t.order, "attempt": attempt,
                                          "log": log.name, "session": self.report.session,
                                          "started_utc": started})
        self.say(f"swarm: study {p.name}, participant {self.participant}: trial {t.order} of "
                 f"{len(self.plan)} ({label}{', repeated' if repeated else ''})")
        request = LogRequest(log, self.participant, label, f"study {p.name}")
        if t.block != self.block_started:  # a block's first trial, or this run's first
            self.block_started = t.block
            self.mark("block_start", block=t.block, condition=t.condition)
        self.mark("trial_start", order=t.order, block=t.block, condition=t.condition,
                  repetition=t.repetition, practice=t.practice, attempt=attempt, log=log.name)
        outcome, wall_s = self.run_trial(settings, request, condition)
        self.mark("trial_end", order=t.order, completed=outcome is not None,
                  success_percent=None if outcome is None else outcome.success_percent)
        if not _ran_to_its_end(outcome, settings.params):  # quit, or stopped by the operator
            self.say(f"swarm: trial {t.order} was stopped before its end; it is repeated "
                     "when this participant runs again")
            return False
        row: dict[str, Any] = {
            "participant": self.participant, "protocol_version": self.version,
            "session": self.report.session, "block": t.block, "order": t.order,
            "condition": t.condition,
            **{rec.option_column(k): v for k, v in condition.options.items()
               if k not in ("seed", "input")},
            "repetition": t.repetition, "practice": t.practice,
            "in_analysis": not t.practice or p.practice_in_analysis, "attempt": attempt,
            "repeated": repeated, "seed": seed, "input": spec, "started_utc": started,
            **rec.outcome_cells(outcome), "wall_s": wall_s, **rec.input_measures(log),
            **self.answers.get(str(t.block), {}), "log": log.name,
            "log_sha256": rec.sha256_of(log)}
        self.rows.append({k: rec.cell(v) for k, v in row.items()})
        rec.write_rows(folder / rec.TRIALS, self.rows, self.columns)
        (folder / rec.CURRENT).unlink(missing_ok=True)
        self.report.rows.append(self.rows[-1])
        if repeated:
            self.report.repeated.append(t.order)
        self.say(f"swarm: trial {t.order}: {outcome.success_percent:.1f}% through "
                 f"{outcome.goal} in {outcome.duration_s:.2f} s")
        return True

    def _operator(self) -> str:
        """The simulated operator of this participant: limits drawn from the study's seed and
        the participant's number, experience the trials they have done."""
        from swarmcli.device.autopilot import operator_spec
        from swarmcli.device.operator import participant_settings

        drawn = participant_settings(self.protocol.seed, self.number + 1)
        return "autopilot:" + operator_spec({**drawn, "experience": str(len(self.rows))})

    def _block_end(self, block: int, ended_now: set[int]) -> None:
        """After a block: its questionnaires (once), then the rest screen (when its time)."""
        p = self.protocol
        self.mark("block_end", block=block)
        if block == 0:
            if self.person:
                self._screen(lambda term: term.wait_for_space(
                    "\nThe practice trials are over. Press space to begin the study."))
            return
        if p.questionnaires and str(block) not in self.answers:
            self.mark("questionnaire_start", block=block)
            answers = self._questionnaires(block)
            self.mark("questionnaire_end", block=block)
            self.answers[str(block)] = answers
            write_json(self.folder / rec.ANSWERS, self.answers)
            for row in self.rows:
                if row["block"] == str(block):
                    row.update({k: rec.cell(v) for k, v in answers.items()})
            rec.write_rows(self.folder / rec.TRIALS, self.rows, self.columns)
            ended_now.add(block)
        k = self.blocks.index(block) + 1
        if (block in ended_now and p.break_every and k % p.break_every == 0
                and k < len(self.blocks)):
            self.mark("rest_start", block=block, seconds=p.rest_s)
            if self.person:
                self._screen(lambda term: _rest(term, p.rest_s, k, len(self.blocks),
                                                self.sleep))
                self.mark("rest_end", block=block)
            else:
                self.say(f"swarm: block {k} of {len(self.blocks)} done; the rest of "
                         f"{p.rest_s:g} s is skipped (no person)")

    def _questionnaires(self, block: int) -> dict[str, Any]:
        p = self.protocol
        if not self.person:
            from swarmcli.study.screens import simulated_answers

            out = simulated_answers(p.seed, self.participant, block, p.questionnaires,
                                    p.tlx_weights, p.likert)
            return {**out, "questionnaire_source": "simulated"}
        from swarmcli.study import screens

        out = {}
        with self.terminal() as term:
            if "nasa-tlx" in p.questionnaires:
                out.update(screens.nasa_tlx(term, p.tlx_weights))
            if "likert" in p.questionnaires:
                out.update(screens.likert(term, p.likert))
        return {**out, "questionnaire_source": "participant"}

    def _screen(self, show: Callable[[Terminal], None]) -> None:
        if not self.person:
            return
        with self.terminal() as term:
            show(term)


@contextlib.contextmanager
def _one_run_at_a_time(folder: Path, participant: str) -> Iterator[None]:
    """Hold the participant's lock (``.lock``, flock: the system drops it when the process
    dies, SIGKILL included): a second run of the same person at the same time is refused."""
    try:
        import fcntl
    except ImportError:  # Windows: no lock
        yield
        return
    with open(folder / ".lock", "a") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ParameterError(f"participant {participant} is being run already (another "
                                 f"swarm study run holds {folder / '.lock'}); allowed: one "
                                 "run per participant at a time") from None
        yield


def _ran_to_its_end(outcome, params) -> bool:
    """A trial that ended by itself: at its time limit, or with no particle left in the
    network (not one the participant stopped or quit; None: quit before it started)."""
    if outcome is None:
        return False
    return (outcome.in_network == 0
            or outcome.duration_s >= params.duration_s - 0.5 * params.major_period_s)


def _instructions(term: Terminal, text: str) -> None:
    from swarmcli.study.screens import instructions

    instructions(term, text)


def _rest(term: Terminal, seconds: float, done: int, total: int, sleep) -> None:
    from swarmcli.study.screens import rest

    rest(term, seconds, done, total, sleep)


def run_participant(study: str | Path, participant: str, **options) -> RunReport:
    return ParticipantRun(study, participant, **options).run()
