"""Pictures: shape.png, the figures' panels and morph.gif are real images of the deformed strip.

Each picture kind is rendered from two tiny runs (a 10 mm strip, 6 x 2 elements of order 2: a
few seconds each), one with a target stretch (coloured by lambda_par, as Fig. 3) and one driven
by mu_ext (coloured by c/c0, as Figs. 4-7), and checked to be a valid PNG or GIF of the
expected pixel size with non-blank content.
"""
from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from hygromorph import __version__, figures
from hygromorph.cli import build_parser, format_summary
from hygromorph.render import (DPI, Panel, caption, field_of, read_surface, render_animation, render_panels,
                               render_shape)
from hygromorph.run import run_scene
from hygromorph.scene import resolve, scene_hash

TINY = {"geometry": {"length": 0.01, "width": 0.002}, "layers": {"top": {"fiber_angle": 45.0}},
        "mesh": {"quality": "custom", "elements_length": 6, "elements_width": 2, "order": 2}}
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def tiny_scene(name: str, load: dict) -> dict:
    return resolve({"name": name, **TINY, "load": load})


@pytest.fixture(scope="module")
def tiny_runs(tmp_path_factory) -> dict[str, Path]:
    """Two converged tiny runs: 'target' (lambda_par = 1.04) and 'wetting' (mu_ext = -30 J/mol)."""
    out = tmp_path_factory.mktemp("tiny")
    runs = {}
    for name, load in (("target", {"kind": "target", "lambda_par": 1.04}), ("wetting", {"kind": "steady", "mu_ext": -30.0})):
        summary = run_scene(tiny_scene(name, load), out / name)
        assert summary["converged"], summary.get("error")
        runs[name] = out / name
    return runs


def content(image: Image.Image) -> dict[str, float]:
    """Distinct colours, the share of pixels unlike the background (the commonest colour) and of
    strongly coloured pixels (channel spread > 60), of an image."""
    rgb = np.asarray(image.convert("RGB")).reshape(-1, 3).astype(int)
    colours, counts = np.unique(rgb, axis=0, return_counts=True)
    background = colours[np.argmax(counts)]
    return {"colours": len(colours),
            "drawn": float(np.mean(np.any(rgb != background, axis=1))),
            "coloured": float(np.mean(rgb.max(axis=1) - rgb.min(axis=1) > 60))}


def assert_picture(image: Image.Image) -> None:
    c = content(image)
    assert c["colours"] >= 64, f"only {c['colours']} distinct colours: a blank or flat picture"
    assert c["drawn"] >= 0.03, f"only {100 * c['drawn']:.1f} % of the pixels differ from the background"
    assert c["coloured"] >= 0.005, f"only {100 * c['coloured']:.2f} % coloured pixels: no coloured top layer"


def test_the_content_check_fails_on_a_uniform_image_and_on_a_grey_sketch():
    with pytest.raises(AssertionError):
        assert_picture(Image.new("RGB", (400, 300), "white"))
    grey = np.full((300, 400, 3), 255, np.uint8)
    grey[100:200, 100:300] = np.linspace(60, 200, 200, dtype=np.uint8)[None, :, None]
    with pytest.raises(AssertionError, match="coloured"):
        assert_picture(Image.fromarray(grey))


def test_the_surface_is_the_closed_outward_boundary_of_the_deformed_strip(tiny_runs):
    surface = read_surface(tiny_runs["target"] / "shape.vtu")
    edges = np.sort(np.concatenate([surface.triangles[:, [0, 1]], surface.triangles[:, [1, 2]],
                                    surface.triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    assert np.all(counts == 2), "every edge of a closed surface borders exactly two faces"
    p = surface.points[surface.triangles]
    volume = np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])).sum() / 6.0  # mm^3, outward normals
    reference = 10.0 * 2.0 * 0.2
    assert 0.97 * reference < volume < 1.10 * reference, "outward faces enclose the strip's volume (det F ~ 1)"
    assert set(np.unique(surface.fields["layer"])) == {1.0, 2.0}


def test_shape_png_is_a_shaded_picture_of_the_expected_size(tiny_runs):
    out = tiny_runs["target"]
    png = out / "shape.png"
    assert png.read_bytes()[:8] == PNG_SIGNATURE, "run_scene wrote shape.png"
    with Image.open(png) as image:
        assert image.format == "PNG" and image.size == (round(11.0 * DPI), round(5.0 * DPI))
        assert_picture(image)


def test_shape_png_of_a_mu_driven_scene_is_coloured_by_c_over_c0(tiny_runs, tmp_path):
    out = tiny_runs["wetting"]
    scene = resolve({"name": "wetting", **TINY, "load": {"kind": "steady", "mu_ext": -30.0}})
    assert field_of(scene) == "c_over_c0" and field_of(tiny_scene("t", {"kind": "target"})) == "lambda_par"
    summary = json.loads((out / "summary.json").read_text())
    png = render_shape(out / "shape.vtu", tmp_path / "again.png", scene, summary)
    with Image.open(png) as image:
        assert image.size == (round(11.0 * DPI), round(5.0 * DPI))
        assert_picture(image)


def test_caption_names_the_scene_and_gives_the_tip_displacement_in_mm():
    summary = {"converged": True, "tip_displacement": [-0.0317, -0.0266, -0.0150], "curvature": [148.0, 0.03],
               "twist": -145.0, "width_curvature": 145.0, "helix_pitch": 0.02125, "helix_radius": 0.00345,
               "turns": 1.65}
    text = caption({"name": "fig3b"}, summary)
    assert text.startswith("fig3b") and "(-31.7, -26.6, -15.0) mm" in text
    assert "twist = -145" in text and "pitch = 21.2 mm" in text and "1/m" in text
    assert "pitch" not in caption({"name": "roll"}, {**summary, "twist": 0.0}), "a roll is not a helix"


def test_a_figure_panel_png_has_one_panel_per_shape_and_a_colour_bar_per_field(tiny_runs, tmp_path):
    panels = [Panel(tiny_runs["target"] / "shape.vtu", "(a) target", "lambda_par", "tip u = ..."),
              Panel(tiny_runs["wetting"] / "shape.vtu", "(b) wetting", "c_over_c0", "tip u = ...")]
    png = render_panels(panels, tmp_path / "fig.png", title="two tiny strips")
    with Image.open(png) as image:
        width, height = (4.4 * 2 + 1.0 * 2) * DPI, (4.0 + 0.45) * DPI
        assert image.format == "PNG" and abs(image.size[0] - width) <= 1 and abs(image.size[1] - height) <= 1
        assert_picture(image)
        left, right = image.crop((0, 0, int(4.4 * DPI), image.size[1])), image.crop(
            (int(4.4 * DPI), 0, int(8.8 * DPI), image.size[1]))
        assert_picture(left)
        assert_picture(right)


def test_morph_gif_has_a_frame_per_time_with_the_time_written_under_it(tiny_runs, tmp_path):
    frames = [(tiny_runs["target"] / "shape.vtu", 0.0, -100.0), (tiny_runs["wetting"] / "shape.vtu", 30.0, -30.0),
              (tiny_runs["wetting"] / "shape.vtu", 60.0, -30.0)]
    gif = render_animation(frames, tmp_path / "morph.gif")
    assert gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    with Image.open(gif) as image:
        assert image.format == "GIF" and image.n_frames == 3 and image.size == (576, 450)
        pictures = []
        for i in range(3):
            image.seek(i)
            pictures.append(image.convert("RGB"))
            assert_picture(pictures[-1])
    a, b, c = (np.asarray(p) for p in pictures)
    assert np.any(a != b), "a different shape gives a different frame"
    label = slice(int(0.9 * b.shape[0]), None)
    assert np.any(b[label] != c[label]), "same shape at a new time: the time label in the bottom strip changes"


def test_figures_reuse_a_run_whose_hash_matches_and_rerun_otherwise(tiny_runs, tmp_path, monkeypatch):
    scene = figures.shipped_scene("fig3b", "draft")
    folder = tmp_path / "fig3b"
    folder.mkdir()
    shutil.copy(tiny_runs["target"] / "shape.vtu", folder / "shape.vtu")
    (folder / "summary.json").write_text(json.dumps({"hash": scene_hash(scene, __version__), "converged": True}))
    calls = []

    def fake_run_scene(scene, out, **kwargs):
        calls.append(out)
        return {"converged": True, "hash": "new"}

    # the module, not the function hygromorph.run of the Python API that shares its name
    monkeypatch.setattr(sys.modules["hygromorph.run"], "run_scene", fake_run_scene)
    _, summary, used = figures.ensure_run("fig3b", "draft", tmp_path)
    assert used == folder and not calls, "a matching run is reused, not recomputed"
    _, _, used = figures.ensure_run("fig3b", "standard", tmp_path)
    assert calls == [tmp_path / "fig3b-standard"] and used == calls[0], "another quality runs beside it"


def test_show_prints_an_aligned_table_with_lengths_in_mm(tiny_runs):
    summary = json.loads((tiny_runs["target"] / "summary.json").read_text())
    lines = format_summary(summary).splitlines()
    rows = {line.split()[0]: line for line in lines if line.startswith("  ")}
    tip = rows["tip_displacement"]
    assert "mm" in tip.split(")")[1] and f"{1e3 * summary['tip_displacement'][0]:.5g}" in tip
    assert "1/m" in rows["curvature"] and " s " in rows["wall_s"] + " "
    unit_columns = {line.index(" 1/m") for line in rows.values() if " 1/m" in line}
    assert len(unit_columns) == 1, "units start in one column"
    assert {"shape:", "solver:", "run:"} <= set(lines)


def test_figures_help_lists_every_option_with_its_default():
    """Every option with a value states its default; an on/off flag shows no "(default: False)"."""
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices["figures"]
    text = " ".join(sub.format_help().split())
    for option, default in (("--out OUT", "(default: results/figures)"), ("--quality", "(default: each scene's mesh.quality)"),
                            ("--from RUNS_DIR", "(default: results)"), ("--figure", "default: all)")):
        assert option in text and default in text.split(option, 2)[-1].split(" --")[0], option
    assert "--quiet" in text and "(default: False)" not in text and "(default: None)" not in text
