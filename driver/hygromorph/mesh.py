"""Structured tetrahedral meshes of the bilayer box with gmsh (MSH 2.2 for FreeFEM's gmshload3).

B = [0, L] x [-W/2, W/2] x [-h_bottom, h_top]. The in-plane rectangle is meshed as a
transfinite surface with alternating diagonals (no preferred shear direction), then extruded
through each layer, so every point of the lines y = 0 and y = +-W/2 on z = 0 at a node column is
a mesh node, the tip point (L, 0, 0) included (the number of elements across is even). Element
lengths may grow geometrically away from the clamp (clamp_grading) and element widths away from
both free edges towards y = 0 (edge_grading).
Physical volumes: 1 top (active) layer, 2 bottom layer. Physical surfaces: 1 clamp face x = 0,
2 other free faces, 3 tip face x = L (every boundary face is tagged, or gmshload3 drops it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

REGION_TOP, REGION_BOTTOM = 1, 2
LABEL_CLAMP, LABEL_FREE, LABEL_TIP = 1, 2, 3


@dataclass(frozen=True)
class BoxMesh:
    """Sizes (m) and element counts of a structured bilayer mesh."""

    length: float
    width: float
    thickness_top: float
    thickness_bottom: float
    elements_length: int
    elements_width: int
    elements_top: int
    elements_bottom: int
    clamp_grading: float = 1.0  # ratio of the last to the first element length along x (>= 1)
    edge_grading: float = 1.0  # ratio of the middle to the edge element width across y (>= 1)


def coarsest_element(length: float, elements: int, grading: float) -> float:
    """The last (largest) element length along x of `elements` graded geometrically by `grading`."""
    if grading == 1.0 or elements == 1:
        return length / elements
    ratio = grading ** (1.0 / (elements - 1))
    return grading * length * (ratio - 1.0) / (ratio ** elements - 1.0)


def finest_element(length: float, elements: int, grading: float) -> float:
    """The first (smallest) element length of `elements` graded geometrically by `grading`."""
    return coarsest_element(length, elements, grading) / grading


def grading_within(length: float, elements: int, largest: float, most: float) -> float:
    """The strongest grading, at most `most`, whose coarsest element is at most `largest` (1 if none is)."""
    if coarsest_element(length, elements, most) <= largest:
        return most
    if coarsest_element(length, elements, 1.0) >= largest:
        return 1.0
    low, high = 1.0, most
    for _ in range(60):  # bisection in log(grading): the coarsest element grows with the grading
        middle = (low * high) ** 0.5
        low, high = (middle, high) if coarsest_element(length, elements, middle) <= largest else (low, middle)
    return math.floor(low * 10.0) / 10.0  # rounded down to a tenth: the coarsest element stays within `largest`


def nested_grading(grading: float, elements: int, coarser: int) -> float:
    """The grading of a row of `coarser` elements whose nodes are every k-th node of `elements`
    graded by `grading` (k = elements / coarser): a geometric row of ratio q grouped k by k is one
    of ratio q^k, so the coarse row's grading is grading^((elements - k) / (elements - 1)). Rows
    that do not divide keep `grading` (not nested)."""
    if grading == 1.0 or coarser >= elements or elements % coarser:
        return grading
    k = elements // coarser
    return grading ** ((elements - k) / (elements - 1))


def write_box_mesh(spec: BoxMesh, path: Path) -> Path:
    """Meshes the box described by `spec` and writes it to `path` (MSH 2.2). Returns `path`."""
    import gmsh

    L, W = spec.length, spec.width
    ht, hb = spec.thickness_top, spec.thickness_bottom
    gmsh.initialize(interruptible=False)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.model.add("bilayer")
        geo = gmsh.model.geo
        corners = [geo.addPoint(0, -W / 2, 0), geo.addPoint(L, -W / 2, 0),
                   geo.addPoint(L, W / 2, 0), geo.addPoint(0, W / 2, 0)]
        # the clamp and tip edges are split at y = 0, so that the mid-line stays a line of nodes
        # when the widths grade towards both free edges
        middles = [geo.addPoint(L, 0, 0), geo.addPoint(0, 0, 0)]
        bottom_edge = geo.addLine(corners[0], corners[1])
        tip_edges = [geo.addLine(corners[1], middles[0]), geo.addLine(middles[0], corners[2])]
        top_edge = geo.addLine(corners[2], corners[3])
        clamp_edges = [geo.addLine(corners[3], middles[1]), geo.addLine(middles[1], corners[0])]
        plane = geo.addPlaneSurface([geo.addCurveLoop([bottom_edge, *tip_edges, top_edge, *clamp_edges])])
        n_x, n_y = spec.elements_length, spec.elements_width // 2
        along = spec.clamp_grading ** (1.0 / max(n_x - 1, 1))  # element lengths grow away from the clamp
        across = spec.edge_grading ** (1.0 / max(n_y - 1, 1))  # element widths grow away from each edge
        geo.mesh.setTransfiniteCurve(bottom_edge, n_x + 1, "Progression", along)
        geo.mesh.setTransfiniteCurve(top_edge, n_x + 1, "Progression", 1.0 / along)
        for towards_middle, towards_edge in (tip_edges, clamp_edges):
            geo.mesh.setTransfiniteCurve(towards_middle, n_y + 1, "Progression", across)
            geo.mesh.setTransfiniteCurve(towards_edge, n_y + 1, "Progression", 1.0 / across)
        geo.mesh.setTransfiniteSurface(plane, "Alternate", corners)
        top = geo.extrude([(2, plane)], 0, 0, ht, numElements=[spec.elements_top])
        bottom = geo.extrude([(2, plane)], 0, 0, -hb, numElements=[spec.elements_bottom])
        geo.synchronize()
        model = gmsh.model
        model.addPhysicalGroup(3, [t for d, t in top if d == 3], REGION_TOP, name="top")
        model.addPhysicalGroup(3, [t for d, t in bottom if d == 3], REGION_BOTTOM, name="bottom")
        tol = 1e-6 * min(ht, hb)
        clamp, tip, free = [], [], []
        for dim, tag in model.getEntities(2):
            x0, y0, z0, x1, y1, z1 = model.getBoundingBox(dim, tag)
            if abs(z0) < tol and abs(z1) < tol:
                continue  # the interface z = 0 is interior
            if x1 < tol:
                clamp.append(tag)
            elif x0 > L - tol * (L / min(ht, hb)):
                tip.append(tag)
            else:
                free.append(tag)
        model.addPhysicalGroup(2, clamp, LABEL_CLAMP, name="clamp")
        model.addPhysicalGroup(2, free, LABEL_FREE, name="free")
        model.addPhysicalGroup(2, tip, LABEL_TIP, name="tip")
        gmsh.option.setNumber("Mesh.MshFileVersion", 2.2)
        model.mesh.generate(3)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.msh")
        gmsh.write(str(tmp))
        tmp.replace(path)
    finally:
        gmsh.finalize()
    return path
