"""A cohort of simulated participants through a study's protocol (issue 32, item 6): the dry
run that tells, before people come, what the protocol's trials give and (with ``swarm study
power``) how many people a question needs.

Each simulated participant runs the protocol headless as ``swarm study run --headless`` runs
a person (``runner.ParticipantRun``: the same counterbalancing row, trials.csv, one log per
trial, resumable). Their operator comes from the built-in population (``device.operator``:
``participant_settings``, drawn from the study's seed and the participant's number) or from a
fitted one (``swarm study fit-operator``'s ``operator-fit.json``): each parameter drawn from a
normal distribution of the population's mean and SD, kept above zero, from ``seed`` and the
participant's number.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from swarmcli.errors import ParameterError
from swarmcli.study.runner import ParticipantRun

MAX_PARTICIPANTS = 1000
STREAM = 0x53494D  # the simulated cohort's random stream


def read_population(path: Path) -> dict[str, dict[str, float]]:
    """The population of an ``operator-fit.json`` (or of a study folder holding one)."""
    from swarmcli.fileio import refuse_special_file
    from swarmcli.study.fit_operator import FITTED

    path = path / FITTED if path.is_dir() else path
    refuse_special_file(path, "--population", allowed="an operator-fit.json of swarm study "
                        "fit-operator")  # a FIFO would block the read
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        population = doc["population"]
        checked = {str(k): {"mean": float(v["mean"]), "sd": float(v["sd"])}
                   for k, v in population.items()}
    except FileNotFoundError:
        raise ParameterError(f"--population {path} does not exist; allowed: an "
                             "operator-fit.json of swarm study fit-operator") from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError, AttributeError):
        raise ParameterError(f"--population {path}: not an operator-fit.json of swarm study "
                             "fit-operator") from None
    if not checked or not all(np.isfinite([v["mean"], v["sd"]]).all() and v["sd"] >= 0
                              for v in checked.values()):
        raise ParameterError(f"--population {path}: its population has no parameters or "
                             "non-finite ones")
    return checked


def drawn_input(population: dict[str, dict[str, float]], seed: int, number: int) -> str:
    """The ``--input`` of simulated participant ``number`` drawn from ``population``."""
    rng = np.random.default_rng([int(seed), STREAM, int(number)])
    values = {k: max(v["mean"] + v["sd"] * rng.standard_normal(), 1e-3 * max(v["mean"], 1e-3))
              for k, v in sorted(population.items())}
    return "autopilot:operator:" + ",".join(f"{k}={x:.4g}" for k, x in values.items())


def simulate(study: str | Path, participants: int, *,
             population: Path | dict[str, dict[str, float]] | None = None,
             seed: int = 1, prefix: str = "S", people_seed: int | None = None,
             say: Callable[[str], None] = lambda s: None) -> list[dict[str, Any]]:
    """Run ``participants`` simulated participants (IDs PREFIX001, ...) through the study;
    those already complete are left as they are (a run stopped half way goes on).
    ``population``: an operator-fit.json (``read_population``), its population as read, or
    None (the built-in population, drawn from the protocol's seed as ``swarm study run
    --headless`` draws it, or from ``people_seed``: other people, the same trials)."""

    if not 1 <= participants <= MAX_PARTICIPANTS:
        raise ParameterError(f"--participants {participants}: allowed: 1 to "
                             f"{MAX_PARTICIPANTS}")
    if not (prefix.isalpha() and prefix.isascii() and 1 <= len(prefix) <= 8):
        raise ParameterError(f"--prefix {prefix!r}: allowed: 1 to 8 letters")
    pop = read_population(population) if isinstance(population, Path) else population
    done = []
    for number in range(1, participants + 1):
        ident = f"{prefix}{number:03d}"
        spec = drawn_input(pop, seed, number) if pop is not None else None
        report = _Simulated(study, ident, headless=True, input_spec=spec, say=say,
                            people_seed=people_seed).run()
        done.append({"participant": ident, "input": spec or "the built-in population",
                     "trials": len(report.rows), "finished": report.finished})
        say(f"swarm study simulate: {number}/{participants} participants ({ident}: "
            f"{len(report.rows)} trials run)")
    return done



class _Simulated(ParticipantRun):
    """A simulated participant whose built-in operator is drawn from ``people_seed`` (None:
    from the protocol's seed, as ParticipantRun draws it), learning as it does."""

    def __init__(self, *args: Any, people_seed: int | None = None, **kw: Any):
        super().__init__(*args, **kw)
        self.people_seed = people_seed

    def _operator(self) -> str:
        if self.people_seed is None:
            return super()._operator()
        from swarmcli.device.autopilot import operator_spec
        from swarmcli.device.operator import participant_settings

        drawn = participant_settings(self.people_seed, self.number + 1)
        return "autopilot:" + operator_spec({**drawn, "experience": str(len(self.rows))})
