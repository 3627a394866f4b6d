"""A study's analysis as one document: the numbers (``--json``), plain text, and a Markdown or
HTML report that embeds the figures (``swarm study analyse``)."""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

from swarmcli.errors import ParameterError
from swarmcli.study import analysis


def study_trials(study: str | Path):
    """Every participant's trials of a study folder (``swarm study run``'s trials.csv), as one
    table with the analysis's column names (``order`` is the trial index)."""
    import pandas as pd

    from swarmcli.study import records as rec
    from swarmcli.study.protocol import load_protocol

    protocol = load_protocol(study)
    rows = []
    for ident in rec.StudyRecord(protocol.folder).data["participants"]:
        rows += rec.read_rows(protocol.folder / "participants" / ident / rec.TRIALS)
    return _as_trials(pd.DataFrame(rows), str(study))


def trials_of_folder(folder: Path, protocol=None):
    """An expert's trials: one participant's folder (its trials.csv), a study folder, or a
    folder of session logs (``swarm steer --log``) matched to ``protocol``'s conditions."""
    import pandas as pd

    from swarmcli.study import records as rec

    own = folder / rec.TRIALS
    if own.is_file():
        return _as_trials(pd.DataFrame(rec.read_rows(own)), str(own))
    if protocol is not None and not (folder / "protocol.toml").is_file() and any(
            folder.glob("*.h5")):
        return _as_trials(pd.DataFrame(logs_as_trials(folder, protocol)), str(folder))
    return study_trials(folder)


def logs_as_trials(folder: Path, protocol) -> list[dict[str, Any]]:
    """The session logs in ``folder`` as trials of the protocol's conditions: a log is a trial
    of the condition whose options it shares on every option the conditions differ in (read
    from the log's parameters, network and flow model); in the order they were made. A log
    that matches no condition, or two, is left out; none matching is one line."""
    from swarmcli.replay.reader import LogReader

    conds = protocol.conditions
    keys = sorted({k for c in conds for k in c.options}
                  - {k for k in conds[0].options
                     if all(c.options.get(k) == conds[0].options[k] for c in conds)})
    found = []
    for path in sorted(folder.glob("*.h5")):
        try:
            with LogReader(path) as r:
                seen = {**r.parameters, "network": str(r.attrs.get("network_name", "")),
                        "flow-model": str(r.attrs.get("flow_model", ""))}
                made = str(r.attrs.get("created_utc", ""))
                success = r.summary.get("success_percent")
        except Exception:  # noqa: BLE001 - not a readable session log: not a trial
            continue
        match = [c for c in conds if all(_same(seen.get(k), c.options.get(k)) for k in keys)]
        if len(match) == 1 and success is not None:
            found.append((made, path.name, match[0].name, float(success)))
    if not found:
        raise ParameterError(f"--expert {folder}: no session log there matches one condition "
                             f"of the protocol (by {', '.join(keys) or 'its options'})")
    return [{"participant": "expert", "condition": cond, "trial_index": i,
             "success_percent": success, "log": name}
            for i, (_, name, cond, success) in enumerate(sorted(found), 1)]


def _same(seen: Any, wanted: Any) -> bool:
    if isinstance(wanted, int | float) and not isinstance(wanted, bool):
        try:
            return math.isclose(float(seen), float(wanted), rel_tol=1e-9, abs_tol=1e-12)
        except (TypeError, ValueError):
            return False
    if isinstance(wanted, str) and isinstance(seen, str):
        return seen == wanted or Path(wanted).stem == seen
    return seen == wanted


def _as_trials(df, source: str):
    from swarmcli.errors import ParameterError

    if df.empty:
        raise ParameterError(f"{source}: no trials yet (swarm study run records them)")
    if "trial_index" not in df.columns and "order" in df.columns:
        df = df.rename(columns={"order": "trial_index"})
    if "in_analysis" in df.columns:  # the runner's own flag: practice and such are out
        df = df.assign(practice=~df["in_analysis"].astype(str).str.lower().isin(
            ("1", "true", "yes")))
    return df


def analyse(trials, *, expert=None, include_practice: bool = False) -> dict[str, Any]:
    """Every part of the analysis of a trials table, as plain data."""
    df = analysis.prepared(trials, include_practice)
    pooled, people = analysis.learning_curves(df)
    doc: dict[str, Any] = {
        "trials": int(len(df)), "participants": int(df["participant"].nunique()),
        "practice_included": include_practice,
        "conditions": analysis.conditions(df),
        "learning": {"pooled": _curve(pooled), "participants": [_curve(c) for c in people]},
        "mixed_model": None, "expert": None, "tlx": analysis.tlx(df),
    }
    doc["mixed_model_note"] = None
    try:
        m = analysis.mixed_model(df)
    except ParameterError as e:  # one person, or no variance: the rest still stands
        doc["mixed_model_note"] = str(e)
    else:
        doc["mixed_model"] = {"formula": m.formula, "groups": m.groups,
                              "observations": m.observations, "terms": m.rows,
                              "participant_variance": m.group_variance,
                              "residual_variance": m.residual_variance,
                              "converged": m.converged}
    if expert is not None:
        doc["expert"] = analysis.against_expert(df, analysis.prepared(expert,
                                                                      include_practice))
    doc["_curves"] = (pooled, people)  # for the figures; dropped from --json
    return doc


def _curve(c) -> dict[str, Any]:
    return {"who": c.who, "trials": int(len(c.t)), "best": c.best,
            "fits": {k: {"formula": f.formula, "params": f.params, "se": f.se, "aic": f.aic,
                         "rss": f.rss, "identified": f.identified}
                     for k, f in c.fits.items()}}


def plain(doc: dict[str, Any]) -> dict[str, Any]:
    """The document without its figures' objects, for JSON (NaN as null)."""
    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items() if not k.startswith("_")}
        if isinstance(v, list):
            return [clean(x) for x in v]
        return v
    return clean(doc)


FIGURES = {"learning": "learning-curves.png", "conditions": "conditions.png",
           "tlx": "nasa-tlx.png"}  # the figures' file names in --plots DIR


def figures(doc: dict[str, Any], folder: Path) -> dict[str, Path]:
    """The figures, written into ``folder``: learning curves, conditions, NASA-TLX."""
    from swarmcli.plots.study import plot_conditions, plot_learning, plot_tlx

    folder.mkdir(parents=True, exist_ok=True)
    pooled, people = doc["_curves"]
    out = {k: folder / v for k, v in FIGURES.items() if k != "tlx" or doc["tlx"]}
    plot_learning(out["learning"], pooled, people)
    plot_conditions(out["conditions"], doc["conditions"])
    if "tlx" in out:
        plot_tlx(out["tlx"], doc["tlx"])
    return out


def _f(v: Any, digits: int = 2) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}" if abs(v) >= 10 ** -digits or v == 0 else f"{v:.2e}"
    return str(v)


def tables(doc: dict[str, Any]) -> list[tuple[str, list[str], list[list[str]]]]:
    """The report's tables: (title, header, rows)."""
    out = [("Success per condition (95 % CI over participants' means)",
            ["condition", "trials", "participants", "mean %", "SD", "CI low", "CI high"],
            [[r["condition"], _f(r["trials"]), _f(r["participants"]), _f(r["mean"]),
              _f(r["sd"]), _f(r["ci95_low"]), _f(r["ci95_high"])] for r in doc["conditions"]])]
    pooled = doc["learning"]["pooled"]
    out.append((f"Learning curve, pooled ({pooled['trials']} trials; lower AIC is better)",
                ["model", "formula", "parameters (SE)", "AIC"],
                [[k, f["formula"], ", ".join(f"{p} {_f(v, 3)} ({_f(f['se'][p], 3)})"
                                             for p, v in f["params"].items())
                  if f["identified"] else "not identified: the data show no such curve",
                  _f(f["aic"], 1)] for k, f in pooled["fits"].items()]))
    m = doc["mixed_model"]
    if m is not None:
        out.append((f"Mixed model: {m['formula']}, random intercept per participant "
                    f"({m['groups']} participants, {m['observations']} trials"
                    f"{'' if m['converged'] else '; did NOT converge'})",
                    ["term", "estimate", "SE", "z", "p", "CI low", "CI high"],
                    [[r["term"], _f(r["estimate"]), _f(r["se"]), _f(r["z"]), _f(r["p"], 4),
                      _f(r["ci95_low"]), _f(r["ci95_high"])] for r in m["terms"]]))
    if doc["expert"]:
        out.append(("Novices against the expert (one-sample t-test of participants' means)",
                    ["condition", "expert %", "novices %", "difference", "t", "p"],
                    [[r["condition"], _f(r["expert_mean"]), _f(r["novice_mean"]),
                      _f(r["difference"]), _f(r["t"]), _f(r["p"], 4)] for r in doc["expert"]]))
    if doc["tlx"]:
        cols = [c for c in doc["tlx"][0] if c != "condition"]
        out.append(("NASA-TLX per condition (means)", ["condition", *[c[4:] for c in cols]],
                    [[r["condition"], *[_f(r[c], 1) for c in cols]] for r in doc["tlx"]]))
    return out


def text(doc: dict[str, Any]) -> str:
    lines = [f"{doc['trials']} trials of {doc['participants']} participants"
             f"{' (practice included)' if doc['practice_included'] else ''}"]
    if doc.get("mixed_model_note"):
        lines.append(f"mixed model: none: {doc['mixed_model_note']}")
    for title, head, rows in tables(doc):
        widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h)
                  for i, h in enumerate(head)]
        lines += ["", title, "  " + "  ".join(h.rjust(w) for h, w in zip(head, widths,
                                                                          strict=True))]
        lines += ["  " + "  ".join(c.rjust(w) for c, w in zip(r, widths, strict=True))
                  for r in rows]
    return "\n".join(lines)


def markdown(doc: dict[str, Any], figs: dict[str, Path], where: Path) -> str:
    parts = [f"# Study analysis\n\n{doc['trials']} trials of {doc['participants']} "
             "participants.\n"]
    for title, head, rows in tables(doc):
        parts.append(f"## {title}\n\n| " + " | ".join(head) + " |\n|" + "---|" * len(head)
                     + "\n" + "".join("| " + " | ".join(r) + " |\n" for r in rows))
    for name, path in figs.items():
        parts.append(f"![{name}]({_relative(path, where)})\n")
    return "\n".join(parts)


def html_page(doc: dict[str, Any], figs: dict[str, Path], where: Path) -> str:
    e = html.escape
    body = [f"<h1>Study analysis</h1><p>{doc['trials']} trials of {doc['participants']} "
            "participants.</p>"]
    for title, head, rows in tables(doc):
        body.append(f"<h2>{e(title)}</h2><table><tr>" + "".join(f"<th>{e(h)}</th>"
                                                              for h in head) + "</tr>"
                    + "".join("<tr>" + "".join(f"<td>{e(c)}</td>" for c in r) + "</tr>"
                              for r in rows) + "</table>")
    body += [f'<p><img src="{e(_relative(p, where))}" alt="{e(n)}"></p>' for n, p in
             figs.items()]
    style = ("body{font-family:sans-serif;max-width:60em;margin:2em auto}table{border-collapse:"
             "collapse}td,th{border:1px solid #999;padding:.2em .6em;text-align:right}")
    return (f"<!doctype html><html><head><meta charset='utf-8'><title>Study analysis</title>"
            f"<style>{style}</style></head><body>{''.join(body)}</body></html>\n")


def _relative(path: Path, report: Path) -> str:
    try:
        return str(path.resolve().relative_to(report.resolve().parent))
    except ValueError:
        return str(path.resolve())
