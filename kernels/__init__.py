"""Pure numeric Numba kernels of rtplan (installed as `rtplan.kernels`).

Arrays and floats in, arrays and floats out; nothing here imports the rest of rtplan.
"""
from .geometry import (barrier, body_frames_into, boundary_distance, collision_cost, convex_overlap, footprints,
                       footprints_into, goal_coordinates, interval_collision_cost, nearest_approach, obstacle_edges,
                       penetration_depth, point_in_convex, point_segment_distance, rect_obstacle_distance,
                       rect_rect_distance, signed_distance, vertex_in_quad)
from .model import rhs, rhs_into, steady_articulation
from .objective import objective_elements, probe_intervals
from .rk4 import defects, defects_at, ends_at, rk4_interval, simulate, simulate_at
from .search import drive, expand, follow, in_goal, track_reverse, vehicle_free

__all__ = [
    "barrier", "boundary_distance", "collision_cost", "convex_overlap", "footprints", "footprints_into",
    "goal_coordinates", "interval_collision_cost", "nearest_approach", "obstacle_edges", "penetration_depth",
    "rect_obstacle_distance", "rect_rect_distance", "body_frames_into", "point_in_convex", "point_segment_distance", "signed_distance", "vertex_in_quad", "rhs", "rhs_into", "steady_articulation",
    "objective_elements", "probe_intervals", "defects", "defects_at", "ends_at", "rk4_interval", "simulate", "simulate_at",
    "drive", "expand", "follow", "in_goal", "track_reverse", "vehicle_free",
]
