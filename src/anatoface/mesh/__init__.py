"""Pure geometry on ``(V, 3) float64`` vertex and ``(F, 3) int64`` face arrays.

Topology (edges, adjacency, boundaries, hop distances), differential quantities
(normals, areas, openness to the outside) and queries (closest points, barycentric
location). No file I/O.
"""

from .closest import (
    MeshClosestPoint,
    barycentric,
    closest_points,
    exhaustive_distances,
    local_closest_points,
    point_triangle_closest,
    points_from_barycentric,
    surface_distances,
)
from .geometry import (
    face_areas,
    face_normals,
    flipped_faces,
    lumped_areas,
    normal_cosines,
    unfold,
    vertex_normals,
)
from .topology import (
    adjacency,
    boundary_edges,
    boundary_loops,
    boundary_vertices,
    check_mesh,
    edge_lengths,
    edges,
    hop_distance,
    weld_seams,
)
from .visibility import fibonacci_directions, openness

__all__ = [
    "MeshClosestPoint", "adjacency", "barycentric", "boundary_edges", "boundary_loops", "boundary_vertices",
    "check_mesh", "closest_points", "edge_lengths", "exhaustive_distances", "edges", "face_areas", "face_normals",
    "fibonacci_directions", "flipped_faces", "hop_distance", "local_closest_points", "lumped_areas", "normal_cosines",
    "openness",
    "point_triangle_closest",
    "points_from_barycentric", "surface_distances", "unfold", "vertex_normals", "weld_seams",
]
