"""Scenes: validation before anything is launched, defaults in one schema, flags the scripts read."""
from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest

from conftest import REPO, run_check
from hygromorph.scene import apply_overrides, freefem_arguments, load_scene_file, resolve
from hygromorph.schema import SceneError, default_scene

BAD_SCENES = {
    # name: (TOML text, the key the message must name, a fragment of the message)
    "misspelt key": ("[layers.top]\nfibre_angle = 30.0\n", "layers.top.fibre_angle", "did you mean 'fiber_angle'"),
    "unknown section": ("[geometri]\nlength = 0.05\n", "geometri", "did you mean 'geometry'"),
    "wrong type": ('[geometry]\nwidth = "wide"\n', "geometry.width", "expected a number"),
    "non-positive size": ("[geometry]\nthickness_top = 0.0\n", "geometry.thickness_top", "out of range"),
    "negative length": ("[geometry]\nlength = -0.05\n", "geometry.length", "out of range"),
    "no element in a layer": ('[mesh]\nquality = "custom"\nelements_top = 0\n', "mesh.elements_top", "out of range"),
    "odd width count": ('[mesh]\nquality = "custom"\nelements_width = 3\n', "mesh.elements_width", "odd"),
    "flat elements": ('[mesh]\nquality = "custom"\nelements_length = 2\n', "mesh.elements_length", "aspect ratio"),
    "sizes without custom": ("[mesh]\nelements_length = 40\n", "mesh.elements_length", "quality = 'custom'"),
    "path finer than the mesh": ('[mesh]\nquality = "custom"\nelements_length = 20\npath_elements_length = 40\n',
                                 "mesh.path_elements_length", "finer than the mesh"),
    "odd path width": ('[mesh]\nquality = "custom"\npath_elements_width = 3\n', "mesh.path_elements_width", "odd"),
    "path and refine": ('[mesh]\nquality = "custom"\nrefine = 2\npath_elements_length = 10\n', "mesh.path_elements_length",
                        "exclude each other"),
    "flat path elements": ('[mesh]\nquality = "custom"\nelements_length = 40\npath_elements_length = 2\n',
                           "mesh.path_elements_length", "aspect ratio"),
    "fiber angle": ("[layers.top]\nfiber_angle = 400.0\n", "layers.top.fiber_angle", "out of range"),
    "mu above 0": ('[load]\nkind = "steady"\nmu_ext = 50.0\n', "load.mu_ext", "out of range"),
    "chi": ("[layers.top]\nflory_chi = 1.5\n", "layers.top.flory_chi", "out of range"),
    "gamma": ("[layers.top]\nanisotropy = -0.1\n", "layers.top.anisotropy", "out of range"),
    "key of the other model": ("[layers.bottom]\nflory_chi = 0.3\n", "layers.bottom.flory_chi", "passive"),
    "unknown load kind": ('[load]\nkind = "wet"\n', "load.kind", "not allowed"),
    "no active layer": ('[layers.top]\nmodel = "passive"\n', "layers.top.model", "no active layer"),
}


@pytest.mark.parametrize("case", sorted(BAD_SCENES))
def test_bad_scene_is_rejected_with_the_key_to_change_and_nothing_launched(tmp_path, case):
    text, key, fragment = BAD_SCENES[case]
    scene = tmp_path / "bad.toml"
    scene.write_text(text)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "hygromorph", "run", str(scene), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert key in proc.stderr and fragment in proc.stderr, proc.stderr
    assert not out.exists(), "a rejected scene must not start a run"


def test_bad_override_is_rejected_like_a_bad_file(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hygromorph", "run", str(REPO / "cases" / "fig3a.toml"), "--out",
                           str(tmp_path / "out"), "--set", "load.lambda_par=abc"], capture_output=True, text=True)
    assert proc.returncode == 2 and "load.lambda_par" in proc.stderr


def test_every_shipped_scene_resolves():
    for path in sorted((REPO / "cases").glob("*.toml")):
        scene = resolve(load_scene_file(path))
        assert scene["name"] == path.stem


def test_overrides_use_toml_syntax():
    scene = resolve(apply_overrides({}, ["layers.top.fiber_angle=30", 'load.kind="steady"', "load.mu_ext=-200"]))
    assert scene["layers"]["top"]["fiber_angle"] == 30.0 and scene["load"]["kind"] == "steady"
    with pytest.raises(SceneError):
        apply_overrides({}, ["no-equals-sign"])


def test_freefem_defaults_equal_the_schema_defaults(tmp_path):
    """A by-hand FreeFem++ run reads the same defaults as the driver's schema (one source of truth)."""
    run_check("steady.edp", ["-hm_dry_run", "1", "-hm_output_dir", str(tmp_path)], tmp_path)
    edp = dict(pd.read_csv(tmp_path / "params.csv", dtype=str).itertuples(index=False, name=None))
    scene = default_scene()
    scene["mesh"].update({"quality": "custom"})
    args = freefem_arguments(resolve({"mesh": {"quality": "custom"}}))
    driver = dict(zip(args[::2], args[1::2]))
    for flag, value in driver.items():
        assert flag in edp, f"{flag} is not read by edp/hm_params.idp"
        if flag in ("-hm_mesh_elements_length", "-hm_mesh_elements_width", "-hm_mesh_elements_top",
                    "-hm_mesh_elements_bottom"):
            continue  # the by-hand mesh; the driver always passes its own
        try:
            assert float(edp[flag]) == pytest.approx(float(value), rel=1e-12), flag
        except ValueError:
            assert edp[flag] == value, flag


def test_every_flag_the_driver_passes_is_read_by_the_script(tmp_path):
    scene = resolve({"layers": {"bottom": {"model": "active"}}, "load": {"kind": "steady"}})
    args = freefem_arguments(scene)
    run_check("steady.edp", args + ["-hm_dry_run", "1", "-hm_output_dir", str(tmp_path)], tmp_path)
    edp = pd.read_csv(tmp_path / "params.csv", dtype=str)
    read = set(edp["flag"])
    missing = [f for f in args[::2] if f not in read]
    assert not missing, f"flags passed but not read (misspelt?): {missing}"


def test_a_preset_drops_its_coarse_load_path_where_the_layers_are_too_thin_for_it():
    # 25 um layers: standard's 1.25 mm elements are 50 times longer than thick (allowed), its
    # 2.5 mm path elements 100 times (not): the path is followed on the standard mesh itself
    thin = resolve({"geometry": {"thickness_top": 2.5e-5, "thickness_bottom": 2.5e-5}, "mesh": {"quality": "standard"}})
    assert (thin["mesh"]["path_elements_length"], thin["mesh"]["path_elements_width"]) == (0, 0)
    assert resolve({"mesh": {"quality": "standard"}})["mesh"]["path_elements_length"] == 20


# ---------------------------------------------------------------- relative humidity

PAPER_HUMIDITIES = {-30.0: 0.98776, -100.0: 0.95978, -350.0: 0.86617, -1000.0: 0.66331}  # at 293 K, R = 8.314


def test_relative_humidity_stands_for_mu_ext_through_mu_equals_rt_ln_rh():
    for mu, rh in PAPER_HUMIDITIES.items():
        scene = resolve({"load": {"kind": "steady", "relative_humidity": rh}})
        assert scene["load"]["mu_ext"] == pytest.approx(mu, abs=0.02)  # RH given to 5 digits
        assert "relative_humidity" not in scene["load"], "a resolved scene holds the chemical potential only"


def test_relative_humidity0_stands_for_mu0_with_the_scenes_temperature():
    import math

    scene = resolve({"environment": {"relative_humidity0": 0.5, "temperature": 310.0}})
    assert scene["environment"]["mu0"] == pytest.approx(8.314 * 310.0 * math.log(0.5), rel=1e-12)


def test_a_scene_given_in_humidity_is_the_same_scene_as_in_chemical_potential():
    from hygromorph.scene import chemical_potential, scene_hash

    mu = chemical_potential(0.9, resolve({})["environment"])
    by_rh = resolve({"load": {"kind": "steady", "relative_humidity": 0.9}})
    by_mu = resolve({"load": {"kind": "steady", "mu_ext": mu}})
    assert scene_hash(by_rh, "v") == scene_hash(by_mu, "v")


HUMIDITY_ERRORS = {
    "both forms of mu_ext": ('[load]\nmu_ext = -30.0\nrelative_humidity = 0.9\n', ("load.relative_humidity", "load.mu_ext")),
    "both forms of mu0": ('[environment]\nmu0 = -100.0\nrelative_humidity0 = 0.9\n',
                          ("environment.relative_humidity0", "environment.mu0")),
    "humidity above 1": ('[load]\nrelative_humidity = 1.2\n', ("load.relative_humidity", "out of range")),
    "humidity 0": ('[environment]\nrelative_humidity0 = 0.0\n', ("environment.relative_humidity0", "out of range")),
    "humidity too dry for mu_ext's range": ('[load]\nrelative_humidity = 1e-6\n', ("load.relative_humidity", "load.mu_ext")),
}


def test_bad_humidity_is_an_error_naming_the_keys_to_change():
    for case, (text, fragments) in HUMIDITY_ERRORS.items():
        with pytest.raises(SceneError) as err:
            import tomllib

            resolve(tomllib.loads(text))
        assert all(f in str(err.value) for f in fragments), (case, str(err.value))


def test_an_override_in_one_form_replaces_the_other_form_of_the_file():
    raw = load_scene_file(REPO / "cases" / "fig5a.toml")  # mu_ext = -350 J/mol
    scene = resolve(apply_overrides(raw, ["load.relative_humidity=0.95978"]))
    assert scene["load"]["mu_ext"] == pytest.approx(-100.0, abs=0.02)
    back = resolve(apply_overrides(apply_overrides(raw, ["load.relative_humidity=0.9"]), ["load.mu_ext=-30.0"]))
    assert back["load"]["mu_ext"] == -30.0


def test_material_takes_relative_humidities_and_names_a_bad_one():
    proc = subprocess.run([sys.executable, "-m", "hygromorph", "material", "--rh", "0.86617", "--format", "csv"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(__import__("io").StringIO(proc.stdout))
    assert table["mu"].iloc[0] == pytest.approx(-350.0, abs=0.02)
    assert table["relative_humidity"].iloc[0] == pytest.approx(0.86617, abs=1e-6)
    bad = subprocess.run([sys.executable, "-m", "hygromorph", "material", "--rh", "1.5"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--rh" in bad.stderr


def test_keys_added_at_their_defaults_keep_every_cached_run_valid():
    """A key in HASH_NEUTRAL_KEYS at its default is left out of the scene's hash, and a section left
    empty by that (contact) as well: runs cached before the key existed keep their folders."""
    import copy

    from hygromorph.scene import scene_hash
    from hygromorph.schema import HASH_NEUTRAL_KEYS, SCHEMA

    scene = resolve({"name": "fig3b"})
    before = copy.deepcopy(scene)
    for section, key in HASH_NEUTRAL_KEYS:
        if before[section].get(key) == SCHEMA[section][key].default:
            before[section].pop(key)
    before = {k: v for k, v in before.items() if v != {}}
    assert "contact" not in before
    assert scene_hash(scene, "v") == scene_hash(before, "v")
    changed = resolve({"name": "fig3b", "contact": {"self": "auto"}})
    assert scene_hash(changed, "v") != scene_hash(scene, "v")
