"""Tables and plots of a sweep folder: one row per finished point, SI units in the column names.

Output folder DIR:
  sweep.json    the sweep: source, varied keys, one entry per point (folder, values)
  <hash>/       one folder per point (points.py)
  table.csv     one row per finished point (converged or failed), SI units in column names
  table.png     curvature, twist and pitch against the first varied key
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd

from .. import __version__
from ..estimate import SWEEP_COLUMNS, estimate_columns
from ..schema import SceneError
from .points import point_state

# Table columns of the summary's vectors, and the unit suffixes of its scalars (SI)
VECTOR_COLUMNS = {"tip_displacement": ("tip_ux", "tip_uy", "tip_uz"), "curvature": ("curvature_k1", "curvature_k2")}
UNIT_SUFFIX = {"m": "m", "1/m": "per_m", "J": "J", "s": "s", "Pa": "Pa", "J/mol": "J_per_mol"}
NOT_OUTPUTS = {"scene", "hash", "units", "converged", "error", "warnings", "freefem_version", "hygromorph_version"}
# Always present, in this order, after the varied keys (further outputs follow them)
CORE_COLUMNS = ("tip_ux_m", "tip_uy_m", "tip_uz_m", "curvature_k1_per_m", "curvature_k2_per_m", "twist_per_m",
                "width_curvature_per_m", "helix_radius_m", "helix_pitch_m", "turns", "self_overlap", *SWEEP_COLUMNS)
TAIL_COLUMNS = ("dofs", "newton_iterations", "load_steps", "wall_s", "peak_rss_bytes", "host", "converged", "error",
                "warnings", "folder")


def column_name(key: str, unit: str) -> str:
    suffix = UNIT_SUFFIX.get(unit, "")
    return key if not suffix or key.endswith("_" + suffix) else f"{key}_{suffix}"


def summary_columns(summary: dict[str, Any]) -> dict[str, Any]:
    """Every scalar output of a summary, vectors split into components, SI units in the names, and the
    estimated discretisation errors of a run (estimate.SWEEP_COLUMNS: empty where it has no estimate)."""
    units = summary.get("units", {})
    row: dict[str, Any] = estimate_columns(summary) if "error_estimate" in summary else {}
    for key, value in summary.items():
        if key in NOT_OUTPUTS or isinstance(value, dict):
            continue
        unit = units.get(key, "")
        if isinstance(value, list):
            names = VECTOR_COLUMNS.get(key, tuple(f"{key}_{i}" for i in range(len(value))))
            for name, component in zip(names, value):
                row[column_name(name, unit)] = component
        else:
            row[column_name(key, unit)] = value
    return row


def point_row(values: dict[str, Any], out: Path, point_hash: str) -> dict[str, Any] | None:
    """The table row of a finished point (None while it is pending)."""
    folder = out / point_hash
    if point_state(folder, point_hash) == "pending":
        return None
    summary = json.loads((folder / "summary.json").read_text())
    row: dict[str, Any] = dict(values)
    row.update(summary_columns(summary))
    try:
        point = json.loads((folder / "point.json").read_text())
    except (OSError, ValueError):
        point = {}
    row["peak_rss_bytes"] = point.get("peak_rss_bytes")
    row["host"] = point.get("host")
    row["converged"] = bool(summary.get("converged"))
    row["error"] = summary.get("error") or ("" if summary.get("converged") else "not converged")
    row["warnings"] = "; ".join(summary.get("warnings", []))
    row["folder"] = point_hash
    return row


def build_table(out: Path, keys: list[str], entries: list[dict[str, Any]]) -> pd.DataFrame:
    """One row per finished entry ({folder, values}) in the given order; columns in a fixed order."""
    rows = [row for e in entries if (row := point_row(e["values"], out, e["folder"])) is not None]
    extra: list[str] = []
    for row in rows:
        extra.extend(c for c in row if c not in keys and c not in CORE_COLUMNS and c not in TAIL_COLUMNS
                     and c not in extra)
    columns = [*keys, *CORE_COLUMNS, *extra, *TAIL_COLUMNS]
    return pd.DataFrame(rows, columns=columns)


def write_csv(table: pd.DataFrame, path: Path) -> None:
    from ..outdir import write_atomic

    write_atomic(path, table.to_csv(index=False))


def write_manifest(out: Path, kind: str, source: Path, keys: list[str], entries: list[dict[str, Any]],
                   extra: dict[str, Any] | None = None) -> None:
    from ..outdir import write_atomic

    manifest = {"kind": kind, "source": str(source), "keys": keys, "hygromorph_version": __version__,
                "points": entries, **(extra or {})}
    write_atomic(out / "sweep.json", json.dumps(manifest, indent=2) + "\n")


def read_manifest(out: Path) -> dict[str, Any]:
    path = out / "sweep.json"
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(str(path), "not found", "give a folder written by `hygromorph sweep`") from None
    except ValueError as err:
        raise SceneError(str(path), f"not valid JSON: {err}") from None


def rebuild_table(out: Path) -> pd.DataFrame:
    """table.csv and table.png from the point folders and sweep.json (`hygromorph table DIR`)."""
    manifest = read_manifest(out)
    table = build_table(out, manifest["keys"], manifest["points"])
    write_csv(table, out / "table.csv")
    plot_table(table, manifest["keys"], out / "table.png")
    return table


def plot_table(table: pd.DataFrame, keys: list[str], path: Path) -> None:
    """Curvature, twist and pitch against keys[0]; one line per value of the other keys."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = table[table["converged"]] if len(table) else table
    fig, axes = plt.subplots(1, 3, figsize=(13, 4), constrained_layout=True)
    x_key, group_keys = keys[0], keys[1:]
    groups = data.groupby(group_keys, sort=True) if group_keys and len(data) else [((), data)]
    panels = ((("curvature_k1_per_m", "k1"), ("curvature_k2_per_m", "k2")), (("twist_per_m", "tau"),),
              (("helix_pitch_m", "pitch"),))
    titles = ("curvature (1/m)", "twist tau (1/m)", "helix pitch (mm)")
    for ax, columns, title in zip(axes, panels, titles):
        for i, (label, group) in enumerate(groups):
            group = group.sort_values(x_key)
            colour = f"C{i % 10}"
            label_text = ", ".join(f"{k}={v}" for k, v in zip(group_keys, label if isinstance(label, tuple) else (label,)))
            for j, (column, short) in enumerate(columns):
                scale = 1e3 if column.endswith("_m") and not column.endswith("per_m") else 1.0
                ax.plot(group[x_key], scale * group[column], marker="o", ms=3, color=colour,
                        linestyle="-" if j == 0 else "--",
                        label=(f"{short} {label_text}".strip() if len(columns) > 1 or label_text else None))
        ax.set_xlabel(x_key)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    save_figure(fig, path)


def save_figure(fig: Any, path: Path) -> None:
    """Writes a matplotlib figure to `path` atomically (never half a PNG) and closes it."""
    from ..render import save_atomic

    save_atomic(fig, path, dpi=110)
