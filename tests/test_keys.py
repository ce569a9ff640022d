"""The scene-key reference is generated from the schema, and docs/keys.md is that output."""
from __future__ import annotations

import subprocess
import sys

from conftest import REPO
from hygromorph.keys import format_markdown, format_text
from hygromorph.schema import HUMIDITY_KEYS, SCHEMA


def test_docs_keys_md_is_the_output_of_hygromorph_keys():
    """Regenerate with `hygromorph keys --format markdown > docs/keys.md` after changing the schema."""
    assert (REPO / "docs" / "keys.md").read_text() == format_markdown() + "\n"


def test_every_schema_key_and_humidity_key_is_in_the_reference_with_its_default():
    text = format_text()
    for section, keys in SCHEMA.items():
        for name, key in keys.items():
            assert f"{section}.{name} = " in text, f"{section}.{name}"
    for section, name in HUMIDITY_KEYS:
        assert f"{section}.{name} = " in text
    assert "geometry.length = 0.05 m" in text and "layers.<layer>.fiber_angle = 45 / 0 deg" in text


def test_hygromorph_keys_prints_the_reference():
    proc = subprocess.run([sys.executable, "-m", "hygromorph", "keys"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.strip() == format_text().strip()
