"""``swarm study analyse``, ``power``, ``fit-operator`` and ``simulate`` (registered on
``study.study_app``): the analysis of a study's trials, the operator fitted to its people, and
the cohort size a question needs, from the study's variance or from simulated studies run in
parallel (the options of ``swarm sweep``: --workers, --scheduler, --dask)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.cli.study import JSON_OPTION, STUDY_ARGUMENT, study_app
from swarmcli.cli.sweep import Dask, Scheduler, Workers
from swarmcli.errors import ParameterError

DEFAULT_REPEATS = 50  # simulated studies per size (swarm study simulate): study.simulations

INCLUDE_PRACTICE = typer.Option("--include-practice",
                                help="count the practice trials too (they are left out)")


def _need_libraries() -> None:
    from swarmcli.study.analysis import require_libraries

    require_libraries()


@study_app.command("analyse")
@reports_errors
def analyse(
    study: Annotated[Path, STUDY_ARGUMENT],
    plots: Annotated[Path | None, typer.Option(
        "--plots", help="folder for the figures: learning curves, conditions, NASA-TLX",
        show_default=False)] = None,
    report: Annotated[Path | None, typer.Option(
        "--report", help="a report that embeds the figures (.md or .html; needs --plots)",
        show_default=False)] = None,
    expert: Annotated[Path | None, typer.Option(
        "--expert", help="an expert's trials: a participant's folder, a study folder, or a "
        "folder of the expert's session logs (matched to the conditions by their options)",
        show_default=False)] = None,
    include_practice: Annotated[bool, INCLUDE_PRACTICE] = False,
    force: Annotated[bool, typer.Option("--force", help="Replace existing figures/report.")
                     ] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Success per condition (mean, SD, 95 % CI), learning curves (exponential and power law,
    AIC), the mixed model success ~ condition + trial index with a random intercept per
    participant, novices against an expert, NASA-TLX per condition."""
    from swarmcli.fileio import check_new_output
    from swarmcli.study import analysis_report as ar

    _need_libraries()
    if plots is not None:
        if plots.exists() and not plots.is_dir():
            raise ParameterError(f"--plots {plots} is a file; allowed: a folder")
        plots.mkdir(parents=True, exist_ok=True)
        for name in ar.FIGURES.values():
            check_new_output(plots / name, "--plots", kind="a figure", force=force)
    if report is not None:
        if report.suffix.lower() not in (".md", ".html"):
            raise ParameterError(f"--report {report}: allowed: a file name ending in .md or "
                                 ".html")
        if plots is None:
            raise ParameterError("--report needs --plots DIR: the folder of the figures it "
                                 "embeds")
        check_new_output(report, "--report", kind="a report", force=force)
    trials = ar.study_trials(study)
    if expert is not None:
        from swarmcli.study.protocol import load_protocol

        experts = ar.trials_of_folder(expert, load_protocol(study))
    else:
        experts = None
    doc = ar.analyse(trials, expert=experts, include_practice=include_practice)
    figs = ar.figures(doc, plots) if plots is not None else {}
    if report is not None:
        from swarmcli.fileio import write_atomic

        text = (ar.markdown(doc, figs, report) if report.suffix.lower() == ".md"
                else ar.html_page(doc, figs, report))
        write_atomic(report, text, f"report {report}")
    if as_json:
        typer.echo(json.dumps(ar.plain(doc), allow_nan=False))
    else:
        typer.echo(ar.text(doc))
        for path in [*figs.values(), *([report] if report is not None else [])]:
            typer.echo(f"wrote {path}")


@study_app.command("power")
@reports_errors
def power(
    study: Annotated[Path, typer.Argument(
        help="a study folder (or its protocol.toml), or a folder of simulated studies "
        "(swarm study simulate --repeats: its simulation.json)", show_default=False)],
    effect: Annotated[str, typer.Option(
        "--effect", help="the effect to detect: 'A vs B: N pp' (B scores N percentage "
        "points above A); of simulated studies also 'A vs B' (as much as they show)",
        show_default=False)],
    participants: Annotated[str | None, typer.Option(
        "--participants", help="cohort sizes, e.g. 8,16,32 [default: a study's 8,16,32; "
        "simulated studies' own]", show_default=False)] = None,
    repeats: Annotated[int | None, typer.Option(
        "--repeats", help="simulated cohorts per size [default: a study's 200; every "
        "finished simulated study]", show_default=False)] = None,
    alpha: Annotated[float, typer.Option("--alpha", help="the significance level")] = 0.05,
    seed: Annotated[int | None, typer.Option(
        "--seed", help="of a study's simulated cohorts [default: 1]", show_default=False)
                    ] = None,
    include_practice: Annotated[bool, INCLUDE_PRACTICE] = False,
    workers: Workers = None,
    scheduler: Scheduler = None,
    dask: Dask = None,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """The probability that the mixed model detects a stated effect at each cohort size: by
    simulating cohorts from the variance this study's trials (or a dry run's) show, or from
    the simulated studies of swarm study simulate --repeats (each cohort analysed by the
    mixed model of swarm study analyse)."""
    from swarmcli.study import analysis
    from swarmcli.study import power as pw
    from swarmcli.study.analysis_report import study_trials
    from swarmcli.study.simulations import is_simulation

    _need_libraries()
    if is_simulation(study):
        if seed is not None:
            raise ParameterError(f"--seed {seed}: simulated studies were seeded by swarm "
                                 "study simulate --seed; allowed: leave it out")
        _simulated_power(study, effect, participants, repeats, alpha, include_practice,
                         (workers, scheduler, dask), as_json)
        return
    for name, value in (("--workers", workers), ("--scheduler", scheduler), ("--dask", dask)):
        if value is not None:
            raise ParameterError(f"{name}: a study's bootstrap runs in this process; allowed: "
                                 "leave it out, or a folder of simulated studies (swarm study "
                                 "simulate --repeats), whose fits run in parallel")
    sizes = pw.parse_sizes("8,16,32" if participants is None else participants)
    repeats = 200 if repeats is None else repeats
    pw.check_run(repeats, alpha)
    df = analysis.prepared(study_trials(study), include_practice)
    stated = pw.parse_effect(effect, sorted(df["condition"].unique()))
    progress = _progress("swarm study power", "cohorts", as_json)
    model = pw.fitted(df, stated)
    rows = pw.power(df, stated, sizes, repeats, alpha, 1 if seed is None else seed, progress,
                    model=model)
    doc: dict[str, Any] = {"effect": {"a": stated.a, "b": stated.b, "points": stated.points},
                           "alpha": alpha, "model": pw.model_doc(model, stated), "sizes": rows}
    if as_json:
        typer.echo(json.dumps(doc, allow_nan=False))
        return
    m = doc["model"]
    lines = [f"power to find {stated.b} {stated.points:+g} pp against {stated.a} (alpha "
             f"{alpha:g}), the mixed model on {repeats} simulated cohorts per size; drawn from "
             f"this study's fit: participants' SD {m['participant_sd']:.3g} pp, residual SD "
             f"{m['residual_sd']:.3g} pp, learning {m['trial_slope']:+.3g} pp per trial, "
             f"{m['designs']} people's designs",
             f"  {'people':>6}  {'power':>6}  95 % CI"]
    lines += [f"  {r['participants']:>6}  {r['power']:6.2f}  {r['ci95_low']:.2f}-"
              f"{r['ci95_high']:.2f}" for r in rows]
    typer.echo("\n".join(lines))


def _progress(command: str, what: str, quiet: bool):
    """A progress callback (done, total): a line on stderr at each tenth, with the time left
    at the pace since the first was done (a pool's start is no pace)."""
    import time

    from swarmcli.study.simulations import eta

    last, first = {"shown": -1}, {"t": 0.0}

    def progress(done: int, total: int) -> None:
        first["t"] = first["t"] or time.perf_counter()
        if not quiet and (10 * done // total) != last["shown"]:
            last["shown"] = 10 * done // total
            left = eta(time.perf_counter() - first["t"], done - 1, total - 1)
            typer.echo(f"{command}: {done}/{total} {what}{left}", err=True)

    return progress


def _backend(options: tuple[int | None, str | None, str | None]):
    """The backend of --workers, --scheduler and --dask; a --scheduler where none listens is
    one line, before anything runs."""
    from swarmcli.sweep.executor import choose, reach

    backend = choose(*options)
    reach(backend)
    return backend


def _simulated_power(out: Path, effect: str, participants: str | None, repeats: int | None,
                     alpha: float, include_practice: bool,
                     options: tuple[int | None, str | None, str | None], as_json: bool) -> None:
    from swarmcli.study import power as pw
    from swarmcli.study import simulations as sims
    from swarmcli.sweep.executor import capped, local_pool, run_tasks

    manifest = sims.read_manifest(out)
    stated = pw.parse_effect(effect, list(manifest["conditions"]), sized=False)
    sizes = pw.parse_sizes(participants) if participants is not None else \
        sorted(int(n) for n in manifest["sizes"])
    if repeats is not None and not 1 <= repeats <= sims.MAX_REPEATS:
        raise ParameterError(f"--repeats {repeats}: allowed: 1 to {sims.MAX_REPEATS} (the "
                             "first that many finished simulated studies)")
    if not 0 < alpha < 1:
        raise ParameterError(f"--alpha {alpha:g}: allowed: above 0 and below 1")
    backend = _backend(options)  # bad --workers, --scheduler or --dask: before any reading
    most = max((people for _, _, people in sims.finished_repeats(out)), default=0)
    again = (f"swarm study simulate {manifest['protocol']} --participants "
             f"{','.join(map(str, sizes))} --repeats {manifest['repeats']} --out {out}")
    if most == 0:
        raise ParameterError(f"{out} holds no finished simulated study yet; allowed: a folder "
                             f"of finished ones (go on with: {again})")
    if max(sizes) > most:
        raise ParameterError(f"--participants {max(sizes)}: the simulated studies in {out} "
                             f"have {most} participants; allowed: sizes up to {most} (or "
                             f"simulate more: {again})")
    jobs = sims.fit_jobs(out, sizes, stated.a, stated.b, include_practice, repeats)
    backend = capped(backend, len(jobs))
    progress = _progress("swarm study power", "simulated studies fitted", as_json)
    fits: list[dict] = []

    def done(result: dict) -> None:
        fits.append(result)
        progress(len(fits), len(jobs))

    if not as_json:
        typer.echo(f"swarm study power: the mixed model on {len(jobs)} simulated studies, on "
                   f"{backend.describe()}", err=True)
    with local_pool(backend) as pool:
        run_tasks(jobs, sims.fit_repeat, backend, done, pool)
    fits.sort(key=lambda f: f["repeat"])
    result = pw.simulated_power(fits, stated, sizes, alpha)
    doc = {"source": "simulated studies", "folder": str(out),
           "effect": {"a": stated.a, "b": stated.b, "points": stated.points}, "alpha": alpha,
           "population": manifest["population"], "seed": manifest["seed"], **result}
    if as_json:
        from swarmcli.study.analysis_report import plain

        typer.echo(json.dumps(plain(doc), allow_nan=False))  # NaN (one study's CI) as null
        return
    sim = result["simulated_difference"]
    what = (f"{stated.b} {stated.points:+g} pp against {stated.a}" if stated.points is not None
            else f"{stated.b} against {stated.a} as simulated")
    ci = (f" (95 % CI {sim['ci95_low']:+.3g} to {sim['ci95_high']:+.3g})"
          if math.isfinite(sim["ci95_low"]) else "")
    lines = [f"power to find {what} (alpha {alpha:g}), the mixed model of swarm study analyse "
             f"on the simulated studies in {out}; their own difference {stated.b} - "
             f"{stated.a}: {sim['estimate']:+.3g} pp{ci} over {sim['studies']} studies"
             + ("" if stated.points is None else
                f", shifted by {result['shift']:+.3g} pp to the stated one"),
             f"  {'people':>6}  {'studies':>7}  {'power':>6}  95 % CI    mean SE"]
    for r in result["sizes"]:
        lines.append(f"  {r['participants']:>6}  {r['repeats']:>7}  {r['power']:6.2f}  "
                     f"{r['ci95_low']:.2f}-{r['ci95_high']:.2f}  {r['mean_se']:6.3g} pp"
                     + (f"  ({r['unfitted']} not fitted)" if r["unfitted"] else ""))
    typer.echo("\n".join(lines))


@study_app.command("fit-operator")
@reports_errors
def fit_operator(
    study: Annotated[Path, STUDY_ARGUMENT],
    grid: Annotated[list[str] | None, typer.Option(
        "--grid", help="NAME=V1,V2,...: an operator parameter's candidate values (repeat for "
        "more) [default: reaction=0.08,0.15,0.25 and direction-sd=5,15,30]",
        show_default=False)] = None,
    seeds: Annotated[int, typer.Option("--seeds", help="trials per grid point and condition")
                     ] = 2,
    include_practice: Annotated[bool, INCLUDE_PRACTICE] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Fit the simulated operator to the participants: per person the grid point nearest
    their success per condition, the population's spread, and how well it predicts a person
    left out. Writes STUDY/operator-fit.json; its --input plays the fitted population."""
    from swarmcli.study import analysis
    from swarmcli.study import fit_operator as fo
    from swarmcli.study.analysis_report import study_trials
    from swarmcli.study.protocol import load_protocol

    _need_libraries()
    if not 1 <= seeds <= 100:
        raise ParameterError(f"--seeds {seeds}: allowed: 1 to 100")
    points = fo.parse_grid(grid)
    protocol = load_protocol(study)
    df = analysis.prepared(study_trials(study), include_practice)
    last = {"shown": -1}

    def progress(done: int, total: int) -> None:
        if not as_json and (10 * done // total) != last["shown"]:
            last["shown"] = 10 * done // total
            typer.echo(f"swarm study fit-operator: {done}/{total} simulated trials", err=True)

    doc = fo.fit(df, fo.simulate_grid(protocol, points, seeds, progress))
    doc["grid"] = {k: list(v) for k, v in points.items()}
    doc["seeds"] = seeds
    path = fo.save(protocol.folder, doc)
    if as_json:
        typer.echo(json.dumps(doc, allow_nan=False))
        return
    conds = doc["conditions"]
    lines = [f"the operator fitted to {len(doc['participants'])} participants on a grid of "
             f"{doc['grid_points']} points x {len(conds)} conditions x {seeds} seeds",
             "  " + f"{'who':<10}" + "".join(f"{k:>14}" for k in doc["grid"])
             + "".join(f"{c + ' obs/sim':>20}" for c in conds)]
    for who, p in doc["participants"].items():
        lines.append("  " + f"{who:<10}" + "".join(f"{p['fit'][k]:>14g}" for k in doc["grid"])
                     + "".join(f"{p['observed'][c]:>11.1f} /{p['simulated'][c]:>6.1f}"
                               for c in conds))
    pop = ", ".join(f"{k} {v['mean']:.3g} (SD {v['sd']:.2g})"
                    for k, v in doc["population"].items())
    held = ", ".join(f"{c} {doc['held_out']['mean_abs_error_pp'][c]:.1f} pp (SD "
                     f"{doc['held_out']['sd_abs_error_pp'][c]:.1f})" for c in conds)
    edge = sorted({k for p in doc["participants"].values() for k in p["at_grid_edge"]})
    if edge:
        lines.append(f"some fits lie on the grid's edge in {', '.join(edge)}: widen --grid "
                     "there to see whether the people lie beyond it")
    lines += [f"population: {pop}",
              f"a person left out, predicted by the others' population: off by {held}",
              f"its input: --input {doc['input']}", f"wrote {path}"]
    typer.echo("\n".join(lines))


@study_app.command("simulate")
@reports_errors
def simulate(
    study: Annotated[Path, STUDY_ARGUMENT],
    participants: Annotated[str, typer.Option(
        "--participants", help="how many simulated participants (IDs PREFIX001, ...); several "
        "cohort sizes (8,16,32), or one with --repeats: simulated studies for swarm study "
        "power, each size's cohorts the first participants of each study")] = "8",
    repeats: Annotated[int | None, typer.Option(
        "--repeats", help="simulated studies, each a study folder under --out, run in "
        "parallel; a rerun skips the finished ones [default with several sizes: "
        f"{DEFAULT_REPEATS}; without: one cohort into STUDY]", show_default=False)] = None,
    out: Annotated[Path | None, typer.Option(
        "--out", help="the folder of the simulated studies (with --repeats or several sizes) "
        "[default: STUDY/simulations]", show_default=False)] = None,
    population: Annotated[Path | None, typer.Option(
        "--population", help="operator-fit.json of swarm study fit-operator (or its study "
        "folder) [default: the built-in population]", show_default=False)] = None,
    seed: Annotated[int, typer.Option(
        "--seed", min=0, help="of the fitted population's draws and the simulated studies")] = 1,
    prefix: Annotated[str, typer.Option(
        "--prefix", help="the simulated IDs' letters (one cohort into STUDY)")] = "S",
    force: Annotated[bool, typer.Option(
        "--force", help="Start over in an --out folder of simulated studies made with other "
        "settings (they are removed).")] = False,
    workers: Workers = None,
    scheduler: Scheduler = None,
    dask: Dask = None,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Run simulated participants through the protocol, headless, as swarm study run
    --headless runs a person: one cohort into STUDY (then swarm study power STUDY draws
    cohorts from its variance), or, with several sizes or --repeats, many simulated studies
    in parallel under --out (then swarm study power OUT counts how often each size's
    cohorts find an effect)."""
    from swarmcli.study.power import parse_sizes

    several = "," in participants or repeats is not None
    say = (lambda line: None) if as_json else (lambda line: typer.echo(line, err=True))
    if not several:
        for name, value in (("--out", out), ("--workers", workers),
                            ("--scheduler", scheduler), ("--dask", dask),
                            ("--force", force or None)):
            if value is not None:
                raise ParameterError(f"{name}: one cohort runs into STUDY in this process (its "
                                     "participants share study.json); allowed with "
                                     "--repeats R or several --participants sizes")
        _one_cohort(study, participants, population, seed, prefix, say, as_json)
        return
    if prefix != "S":
        raise ParameterError(f"--prefix {prefix!r}: simulated studies name their "
                             "participants S001, ...; allowed: leave it out")
    _studies(study, parse_sizes(participants),
             DEFAULT_REPEATS if repeats is None else repeats, out, population, seed, force,
             (workers, scheduler, dask), say, as_json)


def _one_cohort(study: Path, participants: str, population: Path | None, seed: int,
                prefix: str, say, as_json: bool) -> None:
    from swarmcli.study.simulate import MAX_PARTICIPANTS
    from swarmcli.study.simulate import simulate as run_cohort

    try:
        count = int(participants)
    except ValueError:
        raise ParameterError(f"--participants {participants!r}: allowed: a number of "
                             f"participants (1 to {MAX_PARTICIPANTS}), or cohort sizes such "
                             "as 8,16,32") from None
    done = run_cohort(study, count, population=population, seed=seed, prefix=prefix, say=say)
    if as_json:
        typer.echo(json.dumps({"participants": done}, allow_nan=False))
        return
    trials = sum(d["trials"] for d in done)
    typer.echo(f"{len(done)} simulated participants, {trials} trials run; next: swarm study "
               f"analyse {study} or swarm study power {study} --effect 'A vs B: N pp'")


def _studies(study: Path, sizes: list[int], repeats: int, out: Path | None,
             population: Path | None, seed: int, force: bool,
             options: tuple[int | None, str | None, str | None], say, as_json: bool) -> None:
    import time

    from swarmcli.study import simulations as sims
    from swarmcli.sweep.executor import capped, local_pool, run_tasks

    sims.check_request(sizes, repeats)
    backend = _backend(options)  # bad --workers, --scheduler or --dask: before any writing
    p = sims.plan(study, sizes, repeats, out=out, population=population, seed=seed,
                  force=force)
    backend = capped(backend, len(p.jobs))
    say(f"swarm study simulate: {sims.describe_cost(p)}, on {backend.describe()}")
    ran: list[dict] = []
    first = {"t": 0.0}

    def done(doc: dict) -> None:
        ran.append(doc)
        first["t"] = first["t"] or time.perf_counter()  # the workers' start is no pace
        say(f"swarm study simulate: {len(ran)}/{len(p.jobs)} studies (r{doc['repeat']:03d}: "
            f"{doc['trials_run']} trials in {doc['wall_s']:.0f} s)"
            f"{sims.eta(time.perf_counter() - first['t'], len(ran) - 1, len(p.jobs) - 1)}")

    try:
        with local_pool(backend) as pool:
            run_tasks(p.jobs, sims.run_repeat, backend, done, pool)
    except KeyboardInterrupt:
        say(f"swarm study simulate: stopped after {len(ran)} of {len(p.jobs)} studies; run the "
            "same command again to go on (finished studies are kept)")
        raise
    finished = p.finished + sum(d["finished"] for d in ran)
    people = max(sizes)
    doc = {"out": str(p.out), "sizes": sizes, "repeats": repeats,
           "participants_per_study": people, "backend": backend.describe(),
           "skipped": p.finished, "finished": finished,
           "run": sorted(ran, key=lambda d: d["repeat"])}
    if as_json:
        typer.echo(json.dumps(doc, allow_nan=False))
        return
    typer.echo(f"{finished} of {repeats} simulated studies of {people} participants in "
               f"{p.out} ({len(ran)} run now, {p.finished} finished before); each size's "
               f"cohorts ({', '.join(map(str, sizes))}) are their first participants; next: "
               f"swarm study power {p.out} --effect 'A vs B: N pp'")
