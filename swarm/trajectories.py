"""Build a scenario's reference trajectory object (SPEC §2)."""

from __future__ import annotations

from swarm.config import Scenario
from swarm.reference import Circle, Lemniscate, Line, Trajectory, Waypoints


def trajectory_of(sc: Scenario) -> Trajectory:
    """The leader's virtual reference unicycle for ``sc.reference``."""
    r = sc.reference
    if r.kind == "circle":
        return Circle(r.radius_m, r.period_s, tuple(r.start_m), r.heading0_rad, r.clockwise)
    if r.kind == "lemniscate":
        return Lemniscate(r.size_m, r.period_s, tuple(r.start_m))
    if r.kind == "line":
        return Line(r.speed_mps, r.heading_rad, tuple(r.start_m))
    return Waypoints(tuple(tuple(p) for p in r.points_m), r.speed_mps, r.turn_radius_m)
