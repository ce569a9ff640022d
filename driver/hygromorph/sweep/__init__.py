"""Parameter sweeps: many points of one base scene, run in parallel, resumable, into one table.

The package, along its seams:

  spec.py      the sweep file (its format is in spec.py's docstring): Point, Sweep, expand_range,
               expand, load_sweep, and plan / plan_sweep, which resolve and check every point's
               scene before anything is launched
  points.py    a point's lifecycle: its folder <hash>/ and state, the point's process, a forced
               rerun's staging folder and swap, recovery after a kill, FolderLock
  runners.py   where points run (LocalRunner, DaskRunner, connect_dask, open_runner), run_points,
               run_sweep, Outcome, ProgressLine
  tables.py    table.csv and table.png from the point folders and sweep.json: summary_columns,
               point_row, build_table, write_csv, write_manifest, read_manifest, rebuild_table,
               save_figure

Output folder DIR:
  sweep.json    the sweep: source, varied keys, one entry per point (folder, values)
  <hash>/       one folder per point, named by scene_hash(resolved scene, hygromorph version),
                holding a run folder (run.py) and point.json (peak memory of the FreeFEM child, the
                host and, on a Dask cluster, the worker that ran it)
  table.csv     one row per finished point (converged or failed), SI units in column names
  table.png     curvature, twist and pitch against the first varied key

Every name is re-exported here: `from hygromorph.sweep import X` (and `from .sweep import X`
inside the package) works as it did when the sweep was one module. Note that the attribute
`hygromorph.sweep` is the API function (hygromorph/__init__.py), not this package: reach the
package through `from hygromorph.sweep import ...`, `from hygromorph.sweep.spec import ...` or
sys.modules["hygromorph.sweep"].
"""
from __future__ import annotations

from .points import (ClusterError, FolderLock, SweepError, _failed_summary, _point_process, _retired_folder, _Stopped,
                     _stop_point, _swap_in, point_main, point_state, recover_point, staging_folder)
from .runners import (DASK_CONNECT_TIMEOUT_S, STOP_GRACE_S, DaskRunner, Ended, LocalRunner, Outcome, ProgressLine,
                      _dask_point, connect_dask, open_runner, run_points, run_sweep)
from .spec import GRID_SLACK, SWEEP_KEYS, Point, Sweep, _values, expand, expand_range, flatten, load_sweep, plan, plan_sweep
from .tables import (CORE_COLUMNS, NOT_OUTPUTS, TAIL_COLUMNS, UNIT_SUFFIX, VECTOR_COLUMNS, build_table, column_name,
                     plot_table, point_row, read_manifest, rebuild_table, save_figure, summary_columns, write_csv,
                     write_manifest)

__all__ = ["Point", "Sweep", "expand_range", "flatten", "expand", "load_sweep", "plan", "plan_sweep",
           "point_state", "staging_folder", "recover_point", "point_main", "SweepError", "ClusterError", "FolderLock",
           "Outcome", "ProgressLine", "Ended", "LocalRunner", "DaskRunner", "connect_dask", "open_runner",
           "run_points", "run_sweep", "column_name", "summary_columns", "point_row", "build_table", "write_csv",
           "write_manifest", "read_manifest", "rebuild_table", "plot_table", "save_figure",
           "SWEEP_KEYS", "GRID_SLACK", "STOP_GRACE_S", "DASK_CONNECT_TIMEOUT_S", "VECTOR_COLUMNS", "UNIT_SUFFIX",
           "NOT_OUTPUTS", "CORE_COLUMNS", "TAIL_COLUMNS"]
