"""The structured bilayer mesh: graded rows along the length and across the width, the lines of
nodes the outputs are read on, and every boundary face tagged."""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np
import pytest

from hygromorph.mesh import LABEL_CLAMP, LABEL_FREE, LABEL_TIP, BoxMesh, finest_element, nested_grading, write_box_mesh

L, W, H = 0.05, 0.005, 1e-4


def node_rows(spec: BoxMesh, tmp_path: Path) -> tuple[np.ndarray, np.ndarray, meshio.Mesh]:
    mesh = meshio.read(write_box_mesh(spec, tmp_path / "box.msh"))
    points = mesh.points
    return np.unique(np.round(points[:, 0], 9)), np.unique(np.round(points[:, 1], 9)), mesh


def test_a_uniform_row_across_the_width_has_equal_elements_and_the_mid_line(tmp_path: Path) -> None:
    xs, ys, _ = node_rows(BoxMesh(L, W, H, H, 10, 4, 1, 1), tmp_path)
    assert np.allclose(np.diff(ys), W / 4) and np.allclose(np.diff(xs), L / 10)
    assert np.isclose(ys, 0.0).any()


def test_the_width_grades_towards_both_free_edges_and_keeps_the_mid_line(tmp_path: Path) -> None:
    xs, ys, _ = node_rows(BoxMesh(L, W, H, H, 10, 8, 1, 1, clamp_grading=5.0, edge_grading=4.0), tmp_path)
    widths = np.diff(ys)
    assert len(widths) == 8 and np.isclose(ys, 0.0).any()
    assert widths == pytest.approx(widths[::-1])  # symmetric about y = 0
    assert widths[3] / widths[0] == pytest.approx(4.0)  # middle over edge
    assert widths[0] == pytest.approx(finest_element(W / 2, 4, 4.0))
    lengths = np.diff(xs)
    assert lengths[-1] / lengths[0] == pytest.approx(5.0)  # the clamp grading is unchanged


def test_every_boundary_face_is_tagged_and_the_interior_ones_are_not(tmp_path: Path) -> None:
    _, _, mesh = node_rows(BoxMesh(L, W, H, H, 6, 4, 1, 1, edge_grading=3.0), tmp_path)
    tags = mesh.cell_data_dict["gmsh:physical"]["triangle"]
    counts = {label: int((tags == label).sum()) for label in (LABEL_CLAMP, LABEL_FREE, LABEL_TIP)}
    # 4 x 2 quads of two triangles on the clamp and the tip; top, bottom (6 x 4 each) and sides (6 x 2 each)
    assert counts == {LABEL_CLAMP: 16, LABEL_TIP: 16, LABEL_FREE: 2 * (2 * 24 + 2 * 12)}
    assert len(tags) == sum(counts.values())


def test_the_load_paths_coarser_row_keeps_its_nodes_on_the_final_rows(tmp_path: Path) -> None:
    fine = BoxMesh(L, W, H, H, 8, 8, 1, 1, edge_grading=4.0)
    coarse = BoxMesh(L, W, H, H, 8, 4, 1, 1, edge_grading=nested_grading(4.0, 4, 2))
    _, fine_ys, _ = node_rows(fine, tmp_path)
    _, coarse_ys, _ = node_rows(coarse, tmp_path)
    assert all(np.isclose(fine_ys, y, rtol=0, atol=1e-12).any() for y in coarse_ys)
