"""The HTML report of a suite run: one self-contained page (no scripts, no CDN: it loads offline) with the
table of every spec's verdict, and for each failing spec a plot of its result against its golden (the worst
column), embedded as a PNG."""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path

import numpy as np

STYLE = """body{font-family:sans-serif;margin:2em;color:#222}table{border-collapse:collapse}
td,th{border:1px solid #bbb;padding:4px 8px;text-align:left;vertical-align:top}th{background:#eee}
.pass{color:#176f2c}.fail{color:#b00020}.error{color:#8a5a00}img{max-width:720px;display:block;margin:0.5em 0}"""


def _worst_column(table: dict, golden: dict) -> str | None:
    best, name = -1.0, None
    for c, want in golden.items():
        got = table.get(c)
        if got is None or got.shape != want.shape or c == "t":
            continue
        ok = np.isfinite(got) & np.isfinite(want)
        d = float(np.max(np.abs(got[ok] - want[ok]), initial=0.0))
        if d > best:
            best, name = d, c
    return name


def _plot(table: dict, golden: dict, column: str, title: str) -> str:
    """A PNG (base64) of the column of the run and of the golden against t."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 2.8))
    t_got = table.get("t", np.arange(len(table[column])))
    t_want = golden.get("t", np.arange(len(golden[column])))
    ax.plot(t_want, golden[column], color="0.5", linewidth=2.5, label="golden")
    ax.plot(t_got, table[column], color="C3", linewidth=1, label="this run")
    ax.set_xlabel("t")
    ax.set_ylabel(column)
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def write_report(folder: Path, items, outcomes, results) -> Path:
    """folder/index.html; returns its path."""
    from hilo_cli.suites.golden import read_table

    folder.mkdir(parents=True, exist_ok=True)
    rows, figures = [], []
    for item, o, (name, verdict, message, secs) in zip(items, outcomes, results):
        rows.append(f"<tr><td>{html.escape(name)}</td><td class='{verdict}'>{verdict.upper()}</td>"
                    f"<td>{secs:.2f}</td><td>{html.escape(message)}</td></tr>")
        gold = item.golden / "trajectory.csv"
        if verdict == "fail" and o.kind == "ran" and gold.is_file():
            want = read_table(gold.read_text(encoding="utf-8"))
            col = _worst_column(o.table, want)
            if col is not None and len(o.table[col]) and not all(math.isnan(v) for v in o.table[col]):
                png = _plot(o.table, want, col, f"{name}: {col}")
                figures.append(f"<h2>{html.escape(name)}</h2><p>{html.escape(message)}</p>"
                               f"<img alt='{html.escape(name)}: {html.escape(col)} against its golden' "
                               f"src='data:image/png;base64,{png}'>")
    counts = {v: sum(1 for r in results if r[1] == v) for v in ("pass", "fail", "error")}
    page = (f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>hilo suite</title>"
            f"<style>{STYLE}</style></head><body><h1>hilo suite</h1>"
            f"<p id='total'>{len(results)} specs: {counts['pass']} passed, {counts['fail']} failed, "
            f"{counts['error']} with spec errors</p>"
            f"<table id='results'><tr><th>spec</th><th>verdict</th><th>seconds</th><th>details</th></tr>"
            f"{''.join(rows)}</table>{''.join(figures)}</body></html>\n")
    out = folder / "index.html"
    out.write_text(page, encoding="utf-8")
    return out
