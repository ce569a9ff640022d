"""A run writes named, SI-unit outputs; failures say what to do and keep what was computed."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import meshio
import pandas as pd
import pytest

from conftest import REPO, SMALL_SCENE

SMALL = SMALL_SCENE


def hygromorph(*args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hygromorph", *args], capture_output=True, text=True,
                          env={**os.environ, **(env or {})}, cwd=REPO)


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("small")
    # on the load path: test_the_clamp_stays_clamped_along_the_whole_load_path inspects its steps
    (tmp / "small.toml").write_text(SMALL + '\n[solver]\nstart = "path"\n')
    proc = hygromorph("run", str(tmp / "small.toml"), "--out", str(tmp / "out"), "--quiet")
    assert proc.returncode == 0, proc.stderr
    return tmp / "out", proc


def test_run_writes_every_output_file(small_run):
    out, proc = small_run
    for name in ("scene.toml", "summary.json", "history.csv", "newton.csv", "midline.csv", "shape.vtu", "shape.png", "log.txt"):
        assert (out / name).stat().st_size > 0, name
    assert "shape.png" in proc.stdout and "summary.json" in proc.stdout


def test_summary_has_the_contract_keys_with_units(small_run):
    out, _ = small_run
    s = json.loads((out / "summary.json").read_text())
    for key in ("tip_displacement", "curvature", "twist", "helix_radius", "helix_pitch", "error_estimate", "dofs", "newton_iterations",
                "load_steps", "wall_s", "converged", "freefem_version", "hygromorph_version"):
        assert key in s, key
    assert s["converged"] is True and len(s["tip_displacement"]) == 3
    assert s["units"]["tip_displacement"] == "m" and s["units"]["curvature"] == "1/m"


def test_tables_have_named_columns(small_run):
    out, _ = small_run
    history = pd.read_csv(out / "history.csv")
    assert {"step", "load_fraction", "newton_iterations", "tip_ux", "tip_uy", "tip_uz"} <= set(history.columns)
    assert history["load_fraction"].iloc[-1] == pytest.approx(1.0)
    midline = pd.read_csv(out / "midline.csv")
    assert {"X", "x_mid", "y_mid", "z_mid", "x_minus", "x_plus", "k1", "k2", "tau"} <= set(midline.columns)
    assert midline["X"].iloc[-1] == pytest.approx(0.01)


def test_paraview_file_carries_displacement_and_layer_fields(small_run):
    out, _ = small_run
    mesh = meshio.read(out / "shape.vtu")
    assert "displacement" in mesh.point_data
    assert {"layer", "lambda_par", "lambda_perp", "fiber", "c_over_c0"} <= set(mesh.cell_data)
    tip = json.loads((out / "summary.json").read_text())["tip_displacement"]
    assert abs(mesh.point_data["displacement"]).max() >= max(abs(v) for v in tip) * 0.999


def test_the_clamp_stays_clamped_along_the_whole_load_path(small_run):
    # Newton never corrects a fixed dof: a predictor that moved the clamp's nodes would leave
    # them there (the co-rotational predictor did, by 0.26 um on Fig. 3(a)).
    out, _ = small_run
    s = json.loads((out / "summary.json").read_text())
    assert s["load_steps"] >= 3
    shape = meshio.read(out / "shape.vtu")
    at_clamp = abs(shape.points[:, 0]) < 1e-12
    assert at_clamp.sum() > 0
    assert abs(shape.point_data["displacement"][at_clamp]).max() < 1e-20  # m; 1e-36 left by the penalty of the first step


def test_shape_png_is_a_real_picture(small_run):
    out, _ = small_run
    data = (out / "shape.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image as mpimg
    image = mpimg.imread(out / "shape.png")
    assert image.shape[0] > 300 and image.shape[1] > 600
    assert image[..., :3].std() > 0.05, "the picture is blank"


def test_show_prints_the_summary(small_run):
    out, _ = small_run
    proc = hygromorph("show", str(out))
    assert proc.returncode == 0 and "tip_displacement" in proc.stdout and " m" in proc.stdout


def test_a_run_that_does_not_converge_says_why_and_keeps_its_history(tmp_path):
    # on the load path, which 2 load steps cannot follow to the full load (from the reduced model's
    # shape the small strip converges in one)
    (tmp_path / "small.toml").write_text(SMALL + '\n[solver]\nmax_steps = 2\nstart = "path"\n')
    proc = hygromorph("run", str(tmp_path / "small.toml"), "--out", str(tmp_path / "out"), "--quiet")
    assert proc.returncode == 3
    assert "solver.max_steps" in proc.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["converged"] is False and s["load_fraction"] < 1
    assert len(pd.read_csv(tmp_path / "out" / "history.csv")) >= 1


def test_missing_freefem_is_one_clear_line(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL)
    proc = hygromorph("run", str(tmp_path / "small.toml"), "--out", str(tmp_path / "out"), "--quiet",
                      env={"HYGROMORPH_FREEFEM": "/nonexistent/FreeFem++"})
    assert proc.returncode == 1
    assert "FreeFem++ not found" in proc.stderr and "make setup" in proc.stderr


def test_an_output_folder_that_cannot_be_made_is_refused_before_anything_runs(tmp_path):
    (tmp_path / "small.toml").write_text(SMALL)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    proc = hygromorph("run", str(tmp_path / "small.toml"), "--out", str(blocker / "out"), "--quiet")
    assert proc.returncode == 1
    assert "cannot create the output folder" in proc.stderr and "--out" in proc.stderr


@pytest.mark.cost(66)  # CPU s (16 Dec), for the order of make check's queue
def test_a_load_path_on_a_coarser_mesh_ends_at_the_same_shape_as_the_path_on_the_mesh_itself(tmp_path):
    # the full-load Newton solve on the 12 x 4 mesh starts from the 6 x 2 path's interpolated
    # solution; both runs converge to 1e-9, so they find the same discrete equilibrium. With one
    # full-load iteration allowed that solve fails, and the path is taken up on the 12 x 4 mesh
    # from the 6 x 2 path's state at a load fraction of at most 0.5, to the same end.
    mesh = "[mesh]\nquality = \"custom\"\nelements_length = 12\nelements_width = 4\norder = 2\n"
    path = "path_elements_length = 6\npath_elements_width = 2\n"
    base = SMALL.split("[mesh]")[0]
    summaries = {}
    for name, extra in (("direct", ""), ("path", path), ("restart", path + "[solver]\nfinal_max_iterations = 1\nstart = \"path\"\n")):
        (tmp_path / f"{name}.toml").write_text(base + mesh + extra)
        proc = hygromorph("run", str(tmp_path / f"{name}.toml"), "--out", str(tmp_path / name), "--quiet")
        assert proc.returncode == 0, proc.stderr
        summaries[name] = json.loads((tmp_path / name / "summary.json").read_text())
    direct = summaries["direct"]
    assert (tmp_path / "path" / "raw" / "final_mesh.msh").exists()
    for name in ("path", "restart"):
        nested = summaries[name]
        assert nested["nested"] == 1 and nested["path_dofs"] < nested["dofs"] == direct["dofs"]
        tip, tip_ref = nested["tip_displacement"], direct["tip_displacement"]
        scale = max(abs(v) for v in tip_ref)
        assert max(abs(a - b) for a, b in zip(tip, tip_ref)) < 1e-6 * scale, name
    assert summaries["path"]["newton_iterations_final"] <= 10
    newton = pd.read_csv(tmp_path / "restart" / "newton.csv")
    restart = newton[(newton["stage"] == "final") & (newton["step"] == 0)]
    assert len(restart) and 0 < restart["load_fraction"].iloc[0] <= 0.5
    assert (newton[newton["stage"] == "final"]["load_fraction"] < restart["load_fraction"].iloc[0]).sum() == 0
