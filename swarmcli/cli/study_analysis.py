"""``swarm study analyse`` and ``swarm study power`` (registered on ``study.study_app``): the
analysis of a study's trials and the cohort size a question needs."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from swarmcli.cli.options import reports_errors
from swarmcli.cli.study import JSON_OPTION, STUDY_ARGUMENT, study_app
from swarmcli.errors import ParameterError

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
    study: Annotated[Path, STUDY_ARGUMENT],
    effect: Annotated[str, typer.Option(
        "--effect", help="the effect to detect: 'A vs B: N pp' (B scores N percentage "
        "points above A)", show_default=False)],
    participants: Annotated[str, typer.Option(
        "--participants", help="cohort sizes, e.g. 8,16,32")] = "8,16,32",
    repeats: Annotated[int, typer.Option("--repeats", help="simulated cohorts per size")] = 200,
    alpha: Annotated[float, typer.Option("--alpha", help="the significance level")] = 0.05,
    seed: Annotated[int, typer.Option("--seed", help="of the simulated cohorts")] = 1,
    include_practice: Annotated[bool, INCLUDE_PRACTICE] = False,
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """The probability that the mixed model detects a stated effect at each cohort size, by
    simulating cohorts from the variance this study's trials (or a dry run's) show."""
    from swarmcli.study import analysis
    from swarmcli.study import power as pw
    from swarmcli.study.analysis_report import study_trials

    _need_libraries()
    sizes = pw.parse_sizes(participants)
    pw.check_run(repeats, alpha)
    df = analysis.prepared(study_trials(study), include_practice)
    stated = pw.parse_effect(effect, sorted(df["condition"].unique()))
    last = {"shown": -1}

    def progress(done: int, total: int) -> None:
        pct = 100 * done // total
        if not as_json and pct // 10 != last["shown"]:
            last["shown"] = pct // 10
            typer.echo(f"swarm study power: {done}/{total} cohorts", err=True)

    model = pw.fitted(df, stated)
    rows = pw.power(df, stated, sizes, repeats, alpha, seed, progress, model=model)
    doc = {"effect": {"a": stated.a, "b": stated.b, "points": stated.points}, "alpha": alpha,
           "model": pw.model_doc(model, stated), "sizes": rows}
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
    participants: Annotated[int, typer.Option(
        "--participants", help="how many simulated participants (IDs PREFIX001, ...)")] = 8,
    population: Annotated[Path | None, typer.Option(
        "--population", help="operator-fit.json of swarm study fit-operator (or its study "
        "folder) [default: the built-in population]", show_default=False)] = None,
    seed: Annotated[int, typer.Option("--seed", help="of the fitted population's draws")] = 1,
    prefix: Annotated[str, typer.Option("--prefix", help="the simulated IDs' letters")] = "S",
    as_json: Annotated[bool, JSON_OPTION] = False,
) -> None:
    """Run a cohort of simulated participants through the protocol, headless, as swarm study
    run --headless runs a person; then swarm study power tells how many people a question
    needs from their variance."""
    from swarmcli.study.simulate import simulate as run_cohort

    done = run_cohort(study, participants, population=population, seed=seed, prefix=prefix,
                      say=lambda line: None if as_json else typer.echo(line, err=True))
    if as_json:
        typer.echo(json.dumps({"participants": done}, allow_nan=False))
        return
    trials = sum(d["trials"] for d in done)
    typer.echo(f"{len(done)} simulated participants, {trials} trials run; next: swarm study "
               f"analyse {study} or swarm study power {study} --effect 'A vs B: N pp'")
