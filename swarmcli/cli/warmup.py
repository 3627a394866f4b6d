"""``swarm warmup``: prepare a machine before a study: compile the kernels, solve the flows.

Compiles (or loads from numba's cache) every kernel of the installed backends, then solves or
finds in the cache the flow field of each trial the options describe (a sweep preset's or
grid's, or a single trial's), one progress line per step on stderr; ``--json`` prints what was
done on stdout (per backend: its ``CompileReport``; ``helper_process``: a second process compiled
part of the kernels beside this one, as a cold cache on two CPUs or more does).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import (
    Config,
    reports_errors,
    solve_progress,
    trial_options,
    warn,
    with_physics_options,
    with_trial_options,
)

BACKENDS = ("installed", "cpu", "cuda")


def _say(line: str) -> None:
    typer.echo(f"swarm: {line}", err=True)


@reports_errors
@with_physics_options
@with_trial_options()
def warmup(
    preset: Annotated[list[str] | None, typer.Option(
        "--preset", help="fig7 | fig8: the flow fields of a swarm sweep preset",
        show_default=False, metavar="NAME")] = None,
    vary: Annotated[list[str] | None, typer.Option(
        "--vary", help="NAME=VALUES as swarm sweep: the flow fields of every grid point",
        show_default=False, metavar="NAME=VALUES")] = None,
    backend: Annotated[str, typer.Option(
        "--backend", help="installed (cpu, and cuda where a GPU and numba-cuda are there) | "
        "cpu | cuda")] = "installed",
    trial_values: dict[str, Any] | None = None,  # with_trial_options
    config: Config = None,
    as_json: Annotated[bool, typer.Option(
        "--json", help="Print one JSON object with what was done.")] = False,
    physics: dict[str, Any] | None = None,  # with_physics_options
) -> None:
    """Prepare this machine before a study: compile the simulation kernels and solve (or find
    in the cache) the flow fields of the given options, e.g. --preset fig7 or --flow 0.02."""
    from swarmcli.errors import ParameterError

    if backend not in BACKENDS:
        raise ParameterError(f"--backend {backend!r}; allowed: {' | '.join(BACKENDS)}")
    settings_list = _trials(trial_options(locals()), config, preset, vary)
    checked = _check_trials(settings_list)
    kernels = []
    for name in ("cpu", "cuda") if backend == "installed" else (backend,):
        report = _kernels(name, required=backend != "installed")
        if report is not None:
            kernels.append(report)
    flows = _flows(settings_list, checked)
    if as_json:
        typer.echo(json.dumps({"kernels": kernels, "flows": flows}, allow_nan=False))


def _trials(options: dict, config: Path | None, preset, vary) -> list:
    """One trial's settings per distinct flow field the options describe."""
    from swarmcli.session.settings import resolve

    if not (preset or vary):
        return [resolve(options, config)]
    from swarmcli.sweep.plan import make_plan
    from swarmcli.sweep.worker import flow_key

    plan = make_plan(options, config, vary=vary, presets=preset, logs=False)
    seen: dict[tuple, object] = {}
    for p in plan.points:
        seen.setdefault(flow_key(p.settings), p.settings)
    return list(seen.values())


def _check_trials(settings_list: list) -> list:
    """Load and check what each flow field needs (``setup.check_trial``: its network, or its
    field file and the network in it, the goal, the start, the grid), before the kernels
    compile for seconds: a wrong --network or --flow-field is one line at once, with nothing
    loaded or said before it. Each network is loaded once."""
    from swarmcli.session.settings import is_3d
    from swarmcli.session.setup import check_trial
    from swarmcli.session.tubes3d import check_tube_trial

    def key(s) -> tuple:  # what check_trial reads and checks
        own = s.flow_field is not None and "network" not in s.given  # the file's network
        return (s.flow_field, None if own else s.network, s.goal, s.start,
                s.params.grid_spacing_m)

    done: dict[tuple, object] = {}
    for s in settings_list:
        if key(s) not in done:  # a 3-D network: its tubes (session.tubes3d)
            done[key(s)] = check_tube_trial(s) if is_3d(s) else check_trial(s)
    return [done[key(s)] for s in settings_list]


def _kernels(backend: str, required: bool) -> dict | None:
    """Compile (or load) the kernels of one backend; None when cuda is not installed here and
    was not asked for by name."""
    from swarmcli.core.compile import warm_kernels
    from swarmcli.core.engine.backend import check_backend
    from swarmcli.errors import SwarmError

    try:
        check_backend(backend)
    except SwarmError as e:
        if required:
            raise
        why = str(e).partition(";")[0].split(", but ", 1)[-1]  # "no usable CUDA GPU ..."
        _say(f"kernels ({backend}): skipped: {why}")
        return None
    _say(f"kernels ({backend}): compiling or loading every kernel...")
    # this process runs no trial: it fills numba's cache and need not load it afterwards
    report = warm_kernels(backend, autopilot=True, sort=True, load=False,
                          tubes=backend == "cpu")
    how = (f"compiled {report.compiled} kernels" if report.compiled else
           f"all {report.loaded} kernels were in the cache")
    where = " in two processes" if report.helper_process else ""
    _say(f"kernels ({backend}): {how} in {report.seconds:.1f} s{where}; "
         f"cache: {report.cache_dir}")
    return report.to_dict()


def _flows(settings_list: list, checked: list) -> list[dict]:
    """Solve (or find in the cache) each trial's flow field, one line each (``checked``: what
    ``_check_trials`` loaded for each)."""
    from swarmcli.core.flow.fem import keep_setups

    keep_setups(len(settings_list) > 1)  # each solve on a mesh starts from the one before's
    try:
        return _solve_flows(settings_list, checked)
    finally:
        keep_setups(False)


def _solve_flows(settings_list: list, checked: list) -> list[dict]:
    from swarmcli.session.settings import is_3d
    from swarmcli.session.setup import prepare_flow

    done = []
    for k, (s, c) in enumerate(zip(settings_list, checked, strict=True), 1):
        what = s.flow_field or f"{s.flow_model} at {s.params.flow_m_per_s:g} m/s"
        if is_3d(s):  # the tubes' flow is solved per trial in milliseconds: nothing to cache
            if not any(d["network"] == s.network for d in done):  # once per network
                _say(f"flow field {k}/{len(settings_list)}: {s.network} is 3-D: its tubes' "
                     "Poiseuille flow is solved with each trial (or read from its --flow-field "
                     "table), nothing to cache")
            done.append({"network": s.network, "flow_model": "poiseuille-tubes" if
                         s.flow_field is None else "cfd-table-3d", "cached_before": False,
                         "seconds": 0.0, "key": ""})
            continue
        t0 = time.perf_counter()
        _raster, flow, _params = prepare_flow(s, True, solve_progress(), warn, checked=c)
        seconds = time.perf_counter() - t0
        cached = bool(flow.info.get("cached")) or s.flow_field is not None
        how = "in the cache" if cached else "solved and cached"
        _say(f"flow field {k}/{len(settings_list)}: {what} in {s.network}: {how} "
             f"({seconds:.1f} s)")
        done.append({"network": s.network, "flow_model": flow.model,
                     "flow_m_per_s": flow.inlet_speed_m_per_s, "cached_before": cached,
                     "seconds": round(seconds, 3), "key": str(flow.info.get("key", ""))})
    return done
