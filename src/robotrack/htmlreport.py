"""The campaign's ``report.html``: one static page with the tables and figures.

No server, no script and no external asset: the style sheet is inline and the figures are
``<img>`` elements with paths relative to the report, so the output folder can be moved or
zipped as a whole and opened in any browser.
"""

from __future__ import annotations

import datetime as _dt
import html
import os
from collections.abc import Sequence
from pathlib import Path

import pandas as pd

from . import __version__
from .report import atomic_write_text, read_json

__all__ = ["render_report", "write_report"]

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;
margin:2em auto;max-width:1200px;padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em}h2{margin-top:1.6em;border-bottom:1px solid #ddd}
.meta{color:#555}.ok{color:#17702a;font-weight:600}.error{color:#b00020;font-weight:600}
table{border-collapse:collapse;font-size:.82em;margin:.5em 0;display:block;overflow-x:auto}
th,td{border:1px solid #ccc;padding:.25em .5em;text-align:right;white-space:nowrap}
th{background:#f2f2f2;position:sticky;top:0}td.l,th.l{text-align:left}
tr.err td{background:#fff0f0}
figure{margin:1em 0;display:inline-block;vertical-align:top;max-width:100%}
figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.85em;color:#555}
.warn{background:#fff7e0;border:1px solid #e0c070;padding:.5em 1em}
"""

_CAPTIONS = {
    "fig3_vs_B": "Fig. 3 (a, c, e): A_r, A_b and U_r against the field B for each bed depth "
    "(mean ± std over trials).",
    "fig3_vs_f": "Fig. 3 (b, d, f): A_r, A_b and U_r against the frequency f for each bed depth "
    "(mean ± std over trials).",
    "fig4e_phi_planes": "Fig. 4e: φ/φ_o in the robot's plane and above it, for each bed depth "
    "(mean ± std over runs).",
    "fig5_reynolds": "Fig. 5: Reynolds numbers of the head and the body against f for each bed.",
    "fig7_forces": "Fig. 7: thrust and the drag components against f for each bed.",
    "fig8_speeds": "Fig. 8: measured and model speeds U_r against f for each bed "
    "(φ fitted per bed).",
}


def _fmt(value: object) -> str:
    if value is None or (isinstance(value, float) and value != value):
        return ""
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _table(
    df: pd.DataFrame | None, *, left: Sequence[str] = (), link: str | None = None, max_rows=500
) -> str:
    if df is None or df.empty:
        return "<p class='meta'>(empty)</p>"
    cols = list(df.columns)
    out = ["<table><thead><tr>"]
    out += [f"<th class='{'l' if c in left else ''}'>{html.escape(str(c))}</th>" for c in cols]
    out.append("</tr></thead><tbody>")
    for _, row in df.head(max_rows).iterrows():
        cls = " class='err'" if str(row.get("status", "ok")) == "error" else ""
        out.append(f"<tr{cls}>")
        for c in cols:
            text = html.escape(_fmt(row[c]))
            if c == link and text:
                text = f"<a href='runs/{text}/'>{text}</a>"
            if c == "status" and text:
                text = f"<span class='{text}'>{text}</span>"
            out.append(f"<td class='{'l' if c in left else ''}'>{text}</td>")
        out.append("</tr>")
    out.append("</tbody></table>")
    if len(df) > max_rows:
        out.append(f"<p class='meta'>({len(df) - max_rows} more rows in the CSV)</p>")
    return "".join(out)


def _figure(rel: str) -> str:
    stem = Path(rel).stem
    caption = _CAPTIONS.get(stem)
    if caption is None:
        if stem.startswith("shapes_hb"):
            caption = "Shapes over one cycle in the co-moving frame (one trial per condition)."
        elif stem.startswith("kymograph_hb"):
            caption = (
                f"{stem}: curvature against arc length (head → tail) and time, one trial of the "
                "condition; dashed: the travelling wave's phase lines at the measured v_phi."
            )
        elif stem.startswith("flow_hb"):
            caption = (
                f"{stem}: the medium's mean flow around the robot (grains linked between "
                "laser-sheet frames; robot's frame when it is in the sheet), one trial."
            )
        else:
            caption = f"{stem} (from the force-model fit)"
    src = html.escape(Path(rel).as_posix(), quote=True)
    return (
        f"<figure><a href='{src}'><img src='{src}' alt='{html.escape(stem)}' loading='lazy'></a>"
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def render_report(
    *,
    summary: pd.DataFrame,
    conditions: pd.DataFrame,
    planes: pd.DataFrame | None = None,
    fit: pd.DataFrame | None = None,
    figures: Sequence[str] = (),
    fit_error: str = "",
    figure_errors: Sequence[str] = (),
    n_skipped: int = 0,
    source: str | None = None,
    fit_notes: Sequence[str] = (),
) -> str:
    """The report page as a string (pure).

    Parameters
    ----------
    summary, conditions, planes, fit : pandas.DataFrame
        ``summary.csv``, ``conditions.csv``, ``planes.csv`` and ``fit/fit.csv``.
    figures : sequence of str
        Figure paths relative to the report (``figures/fig3_vs_B.png``).
    fit_error : str
        Why the fit failed, if it did.
    figure_errors : sequence of str
        Figures that could not be drawn.
    n_skipped : int
        Runs skipped because they were complete.
    source : str, optional
        The manifest or folder the campaign came from.
    fit_notes : sequence of str
        The fit's notes (rows skipped, beds not fitted), shown under its table.

    Returns
    -------
    str
        A complete HTML5 document.
    """
    n = len(summary)
    n_err = int((summary["status"] == "error").sum()) if n else 0
    stamp = _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        "<title>robotrack campaign report</title>",
        f"<style>{_CSS}</style></head><body>",
        "<h1>robotrack campaign report</h1>",
        f"<p class='meta'>{html.escape(source or '')} · robotrack {html.escape(__version__)} · "
        f"{stamp}</p>",
        f"<p><b>{n}</b> runs: <span class='ok'>{n - n_err} ok</span>, "
        f"<span class='{'error' if n_err else 'ok'}'>{n_err} failed</span>"
        f"{f', {n_skipped} reused from an earlier batch' if n_skipped else ''}.</p>",
    ]
    if n_err:
        failed = summary.loc[summary["status"] == "error", ["run_id", "path", "error"]]
        parts += ["<h2>Failed runs</h2>", _table(failed, left=("run_id", "path", "error"))]
    if fit_error:
        parts.append(f"<p class='warn'>The force-model fit failed: {html.escape(fit_error)}</p>")
    for err in figure_errors:
        parts.append(f"<p class='warn'>Figure not drawn: {html.escape(err)}</p>")
    parts.append("<h2>Figures</h2>")
    parts.append("".join(_figure(f) for f in figures) or "<p class='meta'>(no figures)</p>")
    parts += [
        "<h2>Conditions (back-lit runs, mean and std over trials)</h2>",
        "<p class='meta'>conditions.csv</p>",
        _table(conditions),
    ]
    if fit is not None:
        parts += ["<h2>Force-model fit</h2>", "<p class='meta'>fit/fit.csv</p>", _table(fit)]
        parts += [f"<p class='warn'>{html.escape(str(n))}</p>" for n in fit_notes]
    if planes is not None and not planes.empty:
        parts += [
            "<h2>Volume fraction (laser runs, mean and std over trials)</h2>",
            "<p class='meta'>planes.csv</p>",
            _table(planes),
        ]
    parts += [
        "<h2>All runs</h2>",
        "<p class='meta'>summary.csv; each run's outputs and figures are in runs/&lt;run_id&gt;/</p>",
        _table(summary, left=("run_id", "path", "kind", "status", "error"), link="run_id"),
        "</body></html>",
    ]
    return "\n".join(parts) + "\n"


def write_report(
    out_dir: str | os.PathLike,
    *,
    summary: pd.DataFrame,
    conditions: pd.DataFrame,
    planes: pd.DataFrame | None = None,
    figures: Sequence[str] = (),
    fit_error: str = "",
    figure_errors: Sequence[str] = (),
    n_skipped: int = 0,
    source: str | None = None,
) -> Path:
    """Write ``out_dir/report.html`` atomically (reads ``fit/fit.csv`` when there is one).

    Returns
    -------
    pathlib.Path
        The report.
    """
    out = Path(out_dir)
    fit = None
    fit_csv = out / "fit" / "fit.csv"
    if fit_csv.is_file():
        try:
            fit = pd.read_csv(fit_csv)
        except (OSError, ValueError):
            fit = None
    notes: list[str] = []
    fit_json = out / "fit" / "run.json"
    if fit is not None and fit_json.is_file():
        try:
            notes = [str(n) for n in read_json(fit_json).get("results", {}).get("notes", [])]
        except (OSError, ValueError, AttributeError):
            notes = []
    text = render_report(
        fit_notes=notes,
        summary=summary,
        conditions=conditions,
        planes=planes,
        fit=fit,
        figures=figures,
        fit_error=fit_error,
        figure_errors=figure_errors,
        n_skipped=n_skipped,
        source=source,
    )
    return atomic_write_text(out / "report.html", text)
