"""The scene-key reference, generated from the schema (`hygromorph keys`; docs/keys.md is its output).

Nothing here is a second copy of a default or a range: every row is read from schema.SCHEMA,
the layer models, the relative-humidity keys and the quality presets.
"""
from __future__ import annotations

from typing import Any

from .schema import ACTIVE_KEYS, HUMIDITY_KEYS, LAYER_DEFAULTS, PASSIVE_KEYS, QUALITY, QUALITY_KEYS, SCHEMA, Key

HEADER = ("key", "default", "unit", "allowed", "meaning")
REGENERATE = "hygromorph keys --format markdown > docs/keys.md"


def _default(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


def _allowed(key: Key) -> str:
    return key.describe_range().removesuffix(f" ({key.unit})") if key.unit else key.describe_range()


def _row(dotted: str, key: Key, default: Any) -> tuple[str, ...]:
    return (dotted, _default(default), key.unit, _allowed(key), key.doc)


def reference_tables() -> list[tuple[str, str, list[tuple[str, ...]]]]:
    """(title, note, rows) for each part of a scene, in the order a scene file is written."""
    tables: list[tuple[str, str, list[tuple[str, ...]]]] = []
    for section, keys in SCHEMA.items():
        rows = [_row(f"{section}.{name}", key, key.default) for name, key in keys.items()]
        rows += [_row(f"{s}.{name}", key, None) for (s, name), (key, _) in HUMIDITY_KEYS.items() if s == section]
        tables.append((f"[{section}]", "", rows))
        if section == "environment":  # the layers come after the environment in a scene file
            tables.extend(_layer_tables())
    quality_rows = [(name, *(str(preset[k]) for k in QUALITY_KEYS)) for name, preset in QUALITY.items()]
    tables.append(("mesh.quality presets", "the mesh keys each preset sets (mesh.quality = \"custom\" takes "
                   "them from the scene instead)", [("preset", *QUALITY_KEYS), *quality_rows]))
    return tables


def _layer_tables() -> list[tuple[str, str, list[tuple[str, ...]]]]:
    tables = []
    for model, keys in (("active", ACTIVE_KEYS), ("passive", PASSIVE_KEYS)):
        defaults = {layer: spec[model] for layer, spec in LAYER_DEFAULTS.items()}
        rows = []
        for name, key in keys.items():
            if name == "model":
                continue
            shown = " / ".join(_default(defaults[layer].get(name)) for layer in LAYER_DEFAULTS)
            rows.append(_row(f"layers.<layer>.{name}", key, None)[:1] + (shown,) + _row("", key, None)[2:])
        by_default = ", ".join(f"{layer}: {spec['model']}" for layer, spec in LAYER_DEFAULTS.items())
        tables.append((f"[layers.top], [layers.bottom] with model = \"{model}\"",
                       f"defaults shown as top / bottom; models by default: {by_default}", rows))
    return tables


def format_markdown() -> str:
    lines = ["# Scene keys", "",
             "Every key a scene file may set, with its default, unit, allowed range and meaning. Every key is "
             "optional; units are SI, angles in degrees. A key that is not listed here is an error naming it.",
             "", f"Generated from the schema (`driver/hygromorph/schema.py`) by `{REGENERATE}`; "
             "`tests/test_keys.py` fails when the two differ.", ""]
    for title, note, rows in reference_tables():
        lines += [f"## {title}", ""]
        if note:
            lines += [note[0].upper() + note[1:] + ".", ""]
        header, body = (rows[0], rows[1:]) if title.endswith("presets") else (HEADER, rows)
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        for row in body:
            cells = [f"`{row[0]}`", *row[1:]]  # in code, so that <layer> is not read as HTML
            lines.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")
        lines.append("")
    return "\n".join(lines)


def format_text() -> str:
    lines = []
    for title, note, rows in reference_tables():
        lines.append(title + (f"  ({note})" if note else ""))
        if title.endswith("presets"):
            widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
            lines += ["  " + "  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows]
        for key, default, unit, allowed, meaning in ([] if title.endswith("presets") else rows):
            lines.append(f"  {key} = {default}{' ' + unit if unit and default != '-' else ''}   ({allowed})")
            lines.append(f"      {meaning}")
        lines.append("")
    return "\n".join(lines)
