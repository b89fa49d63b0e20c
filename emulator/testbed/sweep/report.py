"""``fcemu sweep-report``: survival, distributions and stability maps of a sweep's dataset.

Information: reads the rows (:func:`.store.read_pandas`: one row per run) into
pandas and asks DuckDB the grouped questions in SQL over that DataFrame (the
same SQL works on ``read_parquet('DIR/rows/*.parquet', union_by_name = true)``,
``docs/sweeps.md``). It reports

* the survival table: per scenario, controller and law (``axes.law``), runs, runs that failed
  (error or timeout: not flights, not counted in the rate), survivors
  (``status = 'ok'`` and not ``crashed``), the survival rate, and the flown runs
  that were not airborne at the trial start (``took_off`` false: a drawn plant
  that could not climb survives by never flying, so look at this column);
* per value of every swept axis (a column with more than one value): the
  survival rate and the median / 90th percentile / maximum of the max tilt, the
  max position error and each settling time (the median of the runs that
  settled, and how many did not);
* stability maps (thesis 7.2.1, "stability bounds"): survival against the
  disturbance magnitude or the transit speed, one curve per controller
  (baseline beside adaptive; adaptive rows appear when the sweep has
  ``axes.controller``; with more than one law swept, per controller / law), with ``--plot`` a PNG per map axis (and a heat map when a second
  axis was swept);
* for the adaptive law, against gamma (``axes.adaptive.gamma``, 1/s), per scenario:
  runs, survival rate, the runs whose fault was identified (``identified_rotor`` not
  null) and the median / maximum of ``identified_at_s`` (summary.json: seconds from the
  fault to the identification), with ``--plot`` a figure of both against gamma
  (``gamma.png``).

Everything is also written to ``DIR/report/``: ``report.md``, ``survival.csv``,
``by_axis.csv`` and the PNGs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from emulator.testbed.sweep.store import read_pandas


def _label(v: Any) -> str:
    """An axis value as a tick label (numbers compact, names as they are)."""
    return f"{v:g}" if isinstance(v, int | float) else str(v)


MAP_AXES = (
    "disturbance_g",
    "disturbance_deg_s2",
    "disturbance_scale",
    "transit_speed_m_s",
    "transit_z_m_s",
)
"""Axes a stability map is drawn against (magnitude of what the law must reject)."""
METRICS = ("max_tilt_deg", "max_position_error_m")
NOT_AXES = {
    "run_index", "seed", "plant_variation_seed", "sweep_seed", "sweep_id", "seconds_requested",
}  # fmt: skip


@dataclass
class Report:
    """The report's tables (pandas DataFrames) and the files written."""

    text: str
    survival: Any
    by_axis: Any
    maps: dict[str, Any] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def swept_axes(df: Any) -> list[str]:
    """Parameter columns with more than one distinct value (axes and drawn plant values excluded)."""
    from emulator.testbed.sweep.execute import axis_column
    from emulator.testbed.sweep.spec import AXES

    cols = [axis_column(a) for a in AXES if a != "seed"]
    return [
        c for c in cols if c in df.columns and df[c].nunique(dropna=True) > 1 and c not in NOT_AXES
    ]


def _survival_sql(con: Any) -> Any:
    return con.execute(
        """
        SELECT scenario, controller, law,
               count(*) AS runs,
               count(*) FILTER (WHERE status <> 'ok') AS failed,
               count(*) FILTER (WHERE status = 'ok' AND NOT crashed) AS survived,
               round(count(*) FILTER (WHERE status = 'ok' AND NOT crashed)::DOUBLE
                     / nullif(count(*) FILTER (WHERE status = 'ok'), 0), 3) AS survival_rate,
               count(*) FILTER (WHERE status = 'ok' AND took_off IS NOT NULL AND NOT took_off)
                   AS not_airborne
        FROM runs GROUP BY scenario, controller, law ORDER BY scenario, controller, law
        """
    ).df()


def _by_axis(con: Any, df: Any, axis: str) -> Any:
    settle = [c for c in df.columns if c.startswith("settling_") and df[c].notna().any()]
    parts = [
        f"quantile_cont({m}, 0.5) FILTER (WHERE status = 'ok') AS {m}_median, "
        f"quantile_cont({m}, 0.9) FILTER (WHERE status = 'ok') AS {m}_p90, "
        f"max({m}) FILTER (WHERE status = 'ok') AS {m}_max"
        for m in METRICS
        if m in df.columns
    ]
    parts += [
        f"quantile_cont({s}, 0.5) AS {s}_median, "
        f"count(*) FILTER (WHERE status = 'ok' AND {s} IS NULL) AS {s}_not_settled"
        for s in settle
    ]
    extra = (", " + ", ".join(parts)) if parts else ""
    return con.execute(
        f"""
        SELECT '{axis}' AS axis, {axis} AS value, scenario, controller, law, flown,
               count(*) AS runs,
               count(*) FILTER (WHERE status = 'ok' AND NOT crashed) AS survived,
               round(count(*) FILTER (WHERE status = 'ok' AND NOT crashed)::DOUBLE
                     / nullif(count(*) FILTER (WHERE status = 'ok'), 0), 3) AS survival_rate
               {extra}
        FROM runs WHERE {axis} IS NOT NULL
        GROUP BY {axis}, scenario, controller, law, flown ORDER BY scenario, controller, law, {axis}
        """
    ).df()


def _fmt_table(df: Any, cols: list[str] | None = None) -> str:
    """A small Markdown table."""
    if cols is not None:
        df = df[[c for c in cols if c in df.columns]]
    head = "| " + " | ".join(str(c) for c in df.columns) + " |"
    sep = "|" + "---|" * len(df.columns)

    def cell(v: Any) -> str:
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return ""
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    rows = ["| " + " | ".join(cell(v) for v in r) + " |" for r in df.itertuples(index=False)]
    return "\n".join([head, sep, *rows])


def build_report(root: Path, plot: bool = False) -> Report:
    """Read the dataset under ``root`` and write ``root/report/`` (see the module docstring)."""
    import duckdb
    import pandas as pd

    df = read_pandas(root)
    if "crashed" not in df.columns:
        df["crashed"] = pd.NA
    if "controller" not in df.columns:
        df["controller"] = "baseline"
    if "law" not in df.columns:  # datasets written before the law axis: the hexamac law flew
        df["law"] = "hexamac"
    df["law"] = df["law"].fillna("hexamac")
    one_law = df["law"].nunique() <= 1
    df["flown"] = df["controller"] if one_law else df["controller"] + " / " + df["law"]
    if "took_off" not in df.columns:
        df["took_off"] = pd.NA
    out = Path(root) / "report"
    out.mkdir(parents=True, exist_ok=True)
    con = duckdb.connect()
    con.register("runs", df)
    survival = _survival_sql(con)
    axes = swept_axes(df)
    by_axis = (
        pd.concat([_by_axis(con, df, a) for a in axes], ignore_index=True)
        if axes
        else pd.DataFrame()
    )
    lines = [f"# Sweep report: {root}", ""]
    n_ok = int((df["status"] == "ok").sum())
    lines.append(f"{len(df)} runs: {n_ok} flown, {len(df) - n_ok} failed (error or timeout).")
    errs = df[df["status"] != "ok"]
    if len(errs):
        lines.append("")
        lines.append("Failed runs (first 10):")
        for r in errs.head(10).itertuples(index=False):
            lines.append(f"* run {r.run_index} ({r.scenario}): {r.status}: {r.error}")
    lines += ["", "## Survival", "", _fmt_table(survival), ""]
    files = [out / "survival.csv"]
    survival.to_csv(files[0], index=False)
    if len(by_axis):
        files.append(out / "by_axis.csv")
        by_axis.to_csv(files[-1], index=False)
        for a in axes:
            sub = by_axis[by_axis["axis"] == a]
            cols = ["value", "scenario", "controller", "law", "runs", "survived", "survival_rate"]
            cols += [
                c for c in sub.columns if c.endswith(("_median", "_p90", "_max", "_not_settled"))
            ]
            sub = sub.dropna(axis=1, how="all")
            lines += [f"## By {a}", "", _fmt_table(sub, cols), ""]
    maps: dict[str, Any] = {}
    for a in MAP_AXES:
        if a in axes:
            m = by_axis[by_axis["axis"] == a][
                ["value", "scenario", "controller", "law", "flown", "runs", "survival_rate"]
            ]
            maps[a] = m
    lines += ["## Stability maps", ""]
    if maps:
        for a, m in maps.items():
            piv = m.pivot_table(
                index="value", columns="flown", values="survival_rate", aggfunc="mean"
            )
            if one_law and "adaptive" not in piv.columns:
                piv["adaptive"] = float("nan")
            lines += [
                f"Survival against {a} (one column per controller"
                + ("" if one_law else " / law")
                + "):",
                "",
                _fmt_table(piv.reset_index()),
                "",
            ]
    else:
        lines += ["No disturbance-magnitude or transit-speed axis was swept.", ""]
    lines += ["## Adaptive law: survival and identification time against gamma", ""]
    gamma = gamma_table(con, df)
    if gamma is not None:
        files.append(out / "gamma.csv")
        gamma.to_csv(files[-1], index=False)
        lines += [
            "identified_at_s: seconds from the fault to the identification (summary.json:"
            " h(e) holds the rotor for 0.25 s with its lambda_hat below 0.9); identified: runs"
            " whose identified_rotor is not null; lambda_below_0_2_at_s: seconds from the fault"
            " until the lost rotor's lambda_hat stays below 0.2.",
            "",
            _fmt_table(gamma),
            "",
        ]
    else:
        lines += ["No gamma axis (axes.adaptive.gamma) was swept.", ""]
    if plot:
        files += _plots(df, by_axis, maps, axes, out)
        if gamma is not None:
            files.append(_gamma_plot(gamma, out))
    text = "\n".join(lines)
    (out / "report.md").write_text(text + "\n")
    files.insert(0, out / "report.md")
    return Report(text, survival, by_axis, maps, files)


def gamma_table(con: Any, df: Any) -> Any:
    """Per scenario and gamma (1/s): runs, survival rate, identified runs, the median and
    maximum ``identified_at_s`` and the median ``lambda_below_0_2_at_s`` (s from the fault
    until lambda_hat of the lost rotor stays below 0.2) of the flown runs; None without a
    gamma axis."""
    if "adaptive_gamma" not in df.columns or not df["adaptive_gamma"].notna().any():
        return None
    ident = "identified_at_s" in df.columns
    rotor = "identified_rotor" in df.columns
    return con.execute(
        "SELECT scenario, adaptive_gamma AS gamma_per_s, count(*) AS runs, "
        "sum(CASE WHEN status = 'ok' AND NOT crashed THEN 1 ELSE 0 END) AS survived, "
        "avg(CASE WHEN status = 'ok' AND NOT crashed THEN 1.0 ELSE 0.0 END) AS survival_rate, "
        + (
            "sum(CASE WHEN status = 'ok' AND identified_rotor IS NOT NULL THEN 1 ELSE 0 END) "
            "AS identified, "
            if rotor
            else "0 AS identified, "
        )
        + (
            "median(identified_at_s) AS identified_at_s_median, "
            "max(identified_at_s) AS identified_at_s_max, "
            if ident
            else "NULL AS identified_at_s_median, NULL AS identified_at_s_max, "
        )
        + (
            "median(lambda_below_0_2_at_s) AS lambda_below_0_2_at_s_median "
            if "lambda_below_0_2_at_s" in df.columns
            else "NULL AS lambda_below_0_2_at_s_median "
        )
        + "FROM runs WHERE adaptive_gamma IS NOT NULL GROUP BY 1, 2 ORDER BY 1, 2"
    ).df()


def _gamma_plot(gamma: Any, out: Path) -> Path:
    """Survival and identification time against gamma, one line per scenario."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for sc, g in gamma.groupby("scenario"):
        g = g.sort_values("gamma_per_s")
        ax1.plot(g["gamma_per_s"], g["survival_rate"], "o-", label=str(sc))
        ax2.plot(
            g["gamma_per_s"],
            g["identified_at_s_median"],
            "o-",
            label=f"{sc} identified_at_s median",
        )
        ax2.plot(
            g["gamma_per_s"], g["identified_at_s_max"], "x--", label=f"{sc} identified_at_s max"
        )
        ax2.plot(
            g["gamma_per_s"],
            g["lambda_below_0_2_at_s_median"],
            "s:",
            label=f"{sc} lambda_hat < 0.2 (median)",
        )
    for ax in (ax1, ax2):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("gamma, 1/s")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax1.set_ylabel("survival rate")
    ax1.set_ylim(-0.05, 1.05)
    ax1.set_title("adaptive law: survival against gamma", fontsize=9)
    ax2.set_ylabel("s after the fault")
    ax2.set_title("identified_at_s and lambda_below_0_2_at_s against gamma", fontsize=9)
    fig.tight_layout()
    p = out / "gamma.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plots(df: Any, by_axis: Any, maps: dict[str, Any], axes: list[str], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files: list[Path] = []
    for a, m in maps.items():
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
        for (sc, ctrl), g in m.groupby(["scenario", "flown"]):
            g = g.sort_values("value")
            ax1.plot(g["value"], g["survival_rate"], "o-", label=f"{sc} {ctrl}")
        ax1.set_xlabel(a)
        ax1.set_ylabel("survival rate")
        ax1.set_ylim(-0.05, 1.05)
        ax1.grid(True, alpha=0.3)
        ax1.set_title(f"stability map: survival against {a}", fontsize=9)
        ax1.legend(fontsize=8)
        ok = df[df["status"] == "ok"]
        for ctrl, g in ok.groupby("flown"):
            colors = ["tab:red" if c else "tab:blue" for c in g["crashed"]]
            ax2.scatter(g[a], g["max_tilt_deg"], c=colors, s=14, label=f"{ctrl} (red: crashed)")
        ax2.set_xlabel(a)
        ax2.set_ylabel("max tilt, deg")
        ax2.grid(True, alpha=0.3)
        ax2.legend(fontsize=8)
        fig.tight_layout()
        p = out / f"stability_{a}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
        others = [o for o in axes if o != a and df[o].nunique() <= 12]
        if others:
            o = others[0]
            piv = (
                df[df["status"] == "ok"]
                .assign(surv=lambda d: (~d["crashed"].astype(bool)).astype(float))
                .pivot_table(index=o, columns=a, values="surv", aggfunc="mean")
            )
            fig, ax = plt.subplots(figsize=(6.5, 4.2))
            im = ax.imshow(piv.values, origin="lower", aspect="auto", vmin=0, vmax=1, cmap="RdYlGn")
            ax.set_xticks(range(len(piv.columns)), [_label(v) for v in piv.columns])
            ax.set_yticks(range(len(piv.index)), [_label(v) for v in piv.index])
            ax.set_xlabel(a)
            ax.set_ylabel(o)
            fig.colorbar(im, label="survival rate")
            fig.tight_layout()
            p = out / f"stability_{a}_vs_{o}.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            files.append(p)
    for a in axes:
        if a in maps:
            continue
        ok = df[df["status"] == "ok"]
        metrics = [m for m in METRICS if m in ok.columns and ok[m].notna().any()]
        if not metrics:
            continue
        fig, axs = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 3.8), squeeze=False)
        for ax, m in zip(axs[0], metrics, strict=True):
            vals = sorted(ok[a].dropna().unique())
            ax.boxplot([ok[ok[a] == v][m].dropna() for v in vals])
            ax.set_xticks(range(1, len(vals) + 1), [_label(v) for v in vals])
            ax.set_xlabel(a)
            ax.set_ylabel(m)
            ax.grid(True, alpha=0.3)
        fig.tight_layout()
        p = out / f"distribution_{a}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        files.append(p)
    return files
