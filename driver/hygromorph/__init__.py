"""hygromorph: steady and transient shapes of soft hygroscopic bilayers (FreeFEM + Python).

Solves the model of Alameen, Lucantonio & DeSimone, "Mechanics and transient morphing of soft
hygroscopic bilayers", with FreeFEM weak forms and Newton iterations (edp/); this package builds
scenes, meshes them with gmsh, launches FreeFEM and turns its raw results into tables.
"""
__version__ = "0.1.0"
