"""hygromorph: steady and transient shapes of soft hygroscopic bilayers (FreeFEM + Python).

Solves the model of Alameen, Lucantonio & DeSimone, "Mechanics and transient morphing of soft
hygroscopic bilayers", with FreeFEM weak forms and Newton iterations (edp/); this package builds
scenes, meshes them with gmsh, launches FreeFEM and turns its raw results into tables.

The Python API (docs/api.md; the same code paths as the `hygromorph` command):

    Scene.load(path) / Scene.from_dict(data)     a scene; .set(dotted_key, value) -> a new Scene, .resolved
    run(scene, out=None, *, quality=None, progress=None, render=True) -> Result
    load_result(folder) -> Result                 .summary, .converged, .midline, .history, .newton, .mesh, .picture
    sweep(sweep, out, *, jobs=None, quality=None, overrides=(), force=False, ...) -> pandas.DataFrame
    design(scene, targets, vary, out, *, quality=None, tol=0.01, max_runs=8, ...) -> pandas.DataFrame
                                                  (design.run_design; docs/design.md; TargetUnreachable)
    HygromorphError                               base of SceneError, FreeFemError, OutputError, SweepError
                                                  (ClusterError), ResultError, NotConverged and Interrupted

    import hygromorph
    scene = hygromorph.Scene.load("cases/fig3b.toml").set("layers.top.fiber_angle", 30)
    result = hygromorph.run(scene, out="results/fig3b-30deg", quality="draft")
"""
__version__ = "0.1.0"

# The submodules run.py, sweep/ and design/ are loaded before the functions run, sweep and design
# take their names in this package: loading a submodule later would rebind hygromorph.run /
# hygromorph.sweep / hygromorph.design to it. (Their contents: `from hygromorph.run import
# run_scene`, or importlib.import_module.)
from . import run as _run_module, sweep as _sweep_module, design as _design_module  # noqa: E402,F401  (numpy, pandas)
from .api import Result, Scene, load_result, run, sweep  # noqa: E402
from .design import TargetUnreachable, run_design as design  # noqa: E402
from .errors import HygromorphError, Interrupted, NotConverged, ResultError  # noqa: E402
from .freefem import FreeFemError  # noqa: E402
from .outdir import OutputError  # noqa: E402
from .schema import SceneError  # noqa: E402
from .sweep import ClusterError, SweepError  # noqa: E402

__all__ = ["Scene", "Result", "run", "sweep", "load_result", "HygromorphError", "SceneError", "FreeFemError",
           "OutputError", "NotConverged", "Interrupted", "ResultError", "SweepError", "ClusterError", "design",
           "TargetUnreachable", "__version__"]
