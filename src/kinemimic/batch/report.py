"""The batch table (Parquet and CSV) and its HTML report with plots (PNG files beside it).

``DIR/results.parquet`` and ``DIR/results.csv``: one row per recording x robot x mode
(:data:`~kinemimic.batch.task.ROW_COLUMNS`). ``DIR/report/index.html``: jobs and failures, falls and
fidelity per dataset and robot, the distributions of fidelity, COM margin and work time, and the worst jobs
first (errors, then falls by fall time, then fidelity), each linking its motion. All written atomically.
"""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from kinemimic.atomic import atomic_path
from kinemimic.batch.task import ROW_COLUMNS
from kinemimic.errors import MissingExtraError

__all__ = ["summary_table", "write_report", "write_table", "frame"]


def frame(rows: list[dict[str, Any]]) -> Any:
    """The rows as a pandas DataFrame with the table's columns and types."""
    try:
        import pandas as pd
    except ImportError:
        raise MissingExtraError("pandas", "batch") from None
    df = pd.DataFrame(rows, columns=list(ROW_COLUMNS))
    for c in ("frames", "limit_hits", "outliers_rejected", "frames_stable", "frames_limit", "frames_corrected",
              "self_collision_ticks"):  # fmt: skip
        df[c] = pd.array(df[c], dtype="Int64")
    df["fell"] = pd.array(df["fell"], dtype="boolean")
    for c in ROW_COLUMNS:
        if c.endswith(("_deg", "_s", "_m")) or c in ("fps", "ms_per_frame"):
            df[c] = pd.to_numeric(df[c], errors="coerce").astype("float64")
    return df


def write_table(rows: list[dict[str, Any]], out: Path) -> dict[str, str]:
    """Write ``results.parquet`` and ``results.csv`` into ``out``; returns their paths."""
    df = frame(rows)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        raise MissingExtraError("pyarrow", "batch") from None
    pq, csv = out / "results.parquet", out / "results.csv"
    with atomic_path(pq) as tmp:
        df.to_parquet(tmp, index=False)
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False)
    return {"parquet": str(pq), "csv": str(csv)}


def summary_table(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per dataset x robot x mode: jobs, failed, simulated, fell, fall rate, fidelity mean and p95 (means over
    files), median COM margin minimum."""
    df = frame(rows)
    out = []
    for (ds, robot, mode), g in df.groupby(["dataset", "robot", "mode"], sort=True, dropna=False):
        ok = g[g["status"] == "ok"]
        sim = ok[ok["fell"].notna()]
        out.append(
            {
                "dataset": ds,
                "robot": robot,
                "mode": mode,
                "jobs": int(len(g)),
                "failed": int((g["status"] != "ok").sum()),
                "simulated": int(len(sim)),
                "fell": int(sim["fell"].sum()) if len(sim) else 0,
                "fall_rate": round(float(sim["fell"].mean()), 3) if len(sim) else None,
                "fidelity_mean_deg": round(float(ok["fidelity_mean_deg"].mean()), 2) if len(ok) else None,
                "fidelity_p95_deg": round(float(ok["fidelity_p95_deg"].mean()), 2) if len(ok) else None,
                "com_margin_min_median_mm": (
                    round(1000 * float(sim["com_margin_min_m"].median()), 1) if len(sim) else None
                ),
            }
        )
    return out


def _missing(v: Any) -> bool:
    import pandas as pd

    return v is None or bool(pd.isna(v))


def _savefig(fig: Any, path: Path) -> str:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, bbox_inches="tight", format="png")
    return path.name


def _plots(df: Any, folder: Path, simulate: bool) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = df[df["status"] == "ok"]
    pngs = []
    groups = ok.groupby(["dataset", "robot"], sort=True)
    labels = [f"{d}\n{r}" for (d, r), _ in groups]
    if len(labels):
        fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(labels)), 3.2))
        data = [g["fidelity_mean_deg"].dropna().to_numpy() for _, g in groups]
        ax.boxplot(data)
        ax.set_xticks(range(1, len(labels) + 1), labels)
        ax.set_ylabel("fidelity, mean error per file (deg)")
        ax.set_title("Fidelity per dataset and robot")
        pngs.append(("Fidelity per dataset and robot", _savefig(fig, folder / "fidelity_by_dataset.png")))
        plt.close(fig)
    if simulate and len(labels):
        sim = ok[ok["fell"].notna()]
        g2 = sim.groupby(["dataset", "robot"], sort=True)
        rates = [100 * float(g["fell"].mean()) for _, g in g2]
        fig, ax = plt.subplots(figsize=(max(5, 0.9 * len(rates)), 3.2))
        ax.bar(range(len(rates)), rates, color="#b5443b")
        ax.set_xticks(range(len(rates)), [f"{d}\n{r}" for (d, r), _ in g2])
        ax.set_ylabel("files that fell (%)")
        ax.set_ylim(0, 100)
        ax.set_title("Falls in physics per dataset and robot")
        pngs.append(("Falls per dataset and robot", _savefig(fig, folder / "falls_by_dataset.png")))
        plt.close(fig)
    cols = [("fidelity_mean_deg", "fidelity, mean (deg)"), ("work_s", "seconds of work per job")]
    if simulate:
        cols.insert(1, ("com_margin_min_m", "COM margin, minimum (m)"))
    fig, axes = plt.subplots(1, len(cols), figsize=(4 * len(cols), 3))
    for ax, (c, name) in zip(axes, cols, strict=True):
        for robot, g in ok.groupby("robot", sort=True):
            v = g[c].dropna().to_numpy()
            if len(v):
                ax.hist(v, bins=30, alpha=0.6, label=str(robot))
        ax.set_xlabel(name)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("jobs")
    pngs.append(("Distributions", _savefig(fig, folder / "distributions.png")))
    plt.close(fig)
    return pngs


def _table_html(records: list[dict[str, Any]], link_col: str | None = None) -> str:
    if not records:
        return "<p>none</p>"
    cols = [c for c in records[0] if c != "_link"]
    head = "".join(f"<th>{html.escape(c)}</th>" for c in cols)
    body = []
    for r in records:
        cells = []
        for c in cols:
            v = r[c]
            text = "" if _missing(v) else html.escape(str(v))
            if c == link_col and r.get("_link"):
                text = f'<a href="{html.escape(r["_link"])}">{text}</a>'
            cells.append(f"<td>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def write_report(rows: list[dict[str, Any]], out: Path, simulate: bool, worst: int = 50) -> Path:
    """Write ``out/report/index.html`` and its PNGs; returns the HTML's path."""
    folder = out / "report"
    folder.mkdir(parents=True, exist_ok=True)
    df = frame(rows)
    pngs = _plots(df, folder, simulate)
    n_err = int((df["status"] != "ok").sum())
    ranked = df.assign(
        _err=(df["status"] != "ok").astype(int),
        _fell=df["fell"].fillna(False).astype(bool).astype(int),
        _ft=df["fall_time_s"].fillna(1e9),
    ).sort_values(["_err", "_fell", "_ft", "fidelity_mean_deg"], ascending=[False, False, True, False])
    worst_rows = []
    for _, r in ranked.head(worst).iterrows():
        rec = {
            "file": r["file"],
            "robot": r["robot"],
            "mode": r["mode"],
            "status": r["status"],
            "fidelity_mean_deg": r["fidelity_mean_deg"],
            "fell": None if _missing(r["fell"]) else bool(r["fell"]),
            "fall_time_s": r["fall_time_s"],
            "com_margin_min_m": r["com_margin_min_m"],
            "error": r["error"],
        }
        if r["status"] == "ok" and r["motion"]:
            rec["_link"] = "../" + str(r["motion"])
        worst_rows.append(rec)
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'><title>kinemimic batch report</title>",
        "<style>body{font-family:sans-serif;margin:1.5em}table{border-collapse:collapse;font-size:13px}"
        "td,th{border:1px solid #ccc;padding:2px 6px;text-align:left}img{max-width:100%}</style></head><body>",
        "<h1>kinemimic batch report</h1>",
        f"<p>{len(df)} jobs ({df['file'].nunique()} recordings x robots x modes), {n_err} failed"
        + (f", {int(df['fell'].fillna(False).astype(bool).sum())} fell in physics" if simulate else "")
        + ". Table: <a href='../results.csv'>results.csv</a>, <a href='../results.parquet'>results.parquet</a>.</p>",
        "<h2>Per dataset and robot</h2>",
        _table_html(summary_table(rows)),
    ]
    for title, name in pngs:
        parts.append(f"<h2>{html.escape(title)}</h2><img src='{html.escape(name)}' alt='{html.escape(title)}'>")
    parts += [f"<h2>Worst {min(worst, len(df))} jobs</h2>", _table_html(worst_rows, link_col="file"), "</body></html>"]
    target = folder / "index.html"
    with atomic_path(target) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")
    return target
