"""Reference trajectories r(t) = (x, y, theta, v, omega) with analytic derivatives (maths §2).

Each trajectory is a frozen dataclass with ``at(t_s) -> (5,)`` in [m, m, rad, m/s, rad/s].
The leader tracks the virtual unicycle r(t); followers track their predecessor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from swarm.model.unicycle import wrap_angle

if TYPE_CHECKING:
    from swarm.config.scenario import Scenario


@dataclass(frozen=True)
class Circle:
    """Circle through the start point, tangent to heading ``heading0_rad`` there.

    Paper scenario: radius 500 m, centre (0, 500), start at the origin heading 0, one lap
    in 200 s: x = 500 sin(W t), y = 500 - 500 cos(W t), W = 2 pi / 200 rad/s.
    """

    radius_m: float = 500.0
    period_s: float = 200.0
    start_m: tuple[float, float] = (0.0, 0.0)
    heading0_rad: float = 0.0
    clockwise: bool = False

    def at(self, t_s: float) -> np.ndarray:
        sgn = -1.0 if self.clockwise else 1.0
        w = sgn * 2.0 * math.pi / self.period_s
        th = self.heading0_rad + w * t_s
        r = sgn * self.radius_m
        # Centre is to the left (ccw) of the start heading: c = p0 + r * (-sin, cos)(theta0).
        x = self.start_m[0] + r * (math.sin(th) - math.sin(self.heading0_rad))
        y = self.start_m[1] - r * (math.cos(th) - math.cos(self.heading0_rad))
        return np.array([x, y, wrap_angle(th), abs(self.radius_m * w), w])


def _from_derivatives(x, y, dx, dy, ddx, ddy) -> np.ndarray:
    v = math.hypot(dx, dy)
    return np.array([x, y, math.atan2(dy, dx), v, (dx * ddy - dy * ddx) / (v * v)])


@dataclass(frozen=True)
class Lemniscate:
    """Figure-eight (lemniscate of Gerono): x = a sin(c t), y = a/2 sin(2 c t), c = 2 pi / T.

    Speed never vanishes (v >= a c / 2... > 0), so heading and turn rate are defined.
    """

    size_m: float = 300.0
    period_s: float = 200.0
    start_m: tuple[float, float] = (0.0, 0.0)

    def at(self, t_s: float) -> np.ndarray:
        a, c = self.size_m, 2.0 * math.pi / self.period_s
        s1, c1 = math.sin(c * t_s), math.cos(c * t_s)
        s2, c2 = math.sin(2 * c * t_s), math.cos(2 * c * t_s)
        return _from_derivatives(
            self.start_m[0] + a * s1,
            self.start_m[1] + 0.5 * a * s2,
            a * c * c1,
            a * c * c2,
            -a * c * c * s1,
            -2.0 * a * c * c * s2,
        )


@dataclass(frozen=True)
class Line:
    """Straight line at constant speed from ``start_m`` along ``heading_rad``."""

    speed_mps: float = 15.0
    heading_rad: float = 0.0
    start_m: tuple[float, float] = (0.0, 0.0)

    def at(self, t_s: float) -> np.ndarray:
        d = self.speed_mps * t_s
        return np.array(
            [
                self.start_m[0] + d * math.cos(self.heading_rad),
                self.start_m[1] + d * math.sin(self.heading_rad),
                wrap_angle(self.heading_rad),
                self.speed_mps,
                0.0,
            ]
        )


@dataclass(frozen=True)
class Waypoints:
    """Polyline through waypoints at constant speed, corners rounded by circular fillets.

    Each interior corner is replaced by the arc of radius ``turn_radius_m`` tangent to both
    legs (shrunk where a leg is too short). After the last waypoint the path goes straight on.
    """

    points_m: tuple[tuple[float, float], ...]
    speed_mps: float = 15.0
    turn_radius_m: float = 50.0
    _pieces: list = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        pts = np.asarray(self.points_m, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) < 2:
            raise ValueError("waypoints: points_m must be a list of >= 2 [x, y] pairs")
        if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) < 1e-9):
            raise ValueError("waypoints: consecutive points must differ")
        object.__setattr__(self, "_pieces", self._build(pts))

    def _build(self, pts: np.ndarray) -> list:
        # A piece is ("line", p0 (2,), heading, length) or ("arc", p0, heading0, length, kappa).
        headings = [math.atan2(*(pts[i + 1] - pts[i])[::-1]) for i in range(len(pts) - 1)]
        lengths = [float(np.linalg.norm(pts[i + 1] - pts[i])) for i in range(len(pts) - 1)]
        trims = [0.0] * len(pts)
        turns = [0.0] * len(pts)
        radii = [0.0] * len(pts)
        for i in range(1, len(pts) - 1):
            turn = wrap_angle(headings[i] - headings[i - 1])
            if abs(turn) < 1e-9:
                continue
            r = self.turn_radius_m
            tan_half = math.tan(abs(turn) / 2)
            # The fillet may use at most half of each adjacent leg.
            r = min(r, 0.5 * lengths[i - 1] / tan_half, 0.5 * lengths[i] / tan_half)
            trims[i], turns[i], radii[i] = r * tan_half, turn, r
        pieces = []
        for i in range(len(pts) - 1):
            hd = headings[i]
            direction = np.array([math.cos(hd), math.sin(hd)])
            start = pts[i] + trims[i] * direction
            length = lengths[i] - trims[i] - trims[i + 1]
            pieces.append(("line", start, hd, length, 0.0))
            if i + 1 < len(pts) - 1 and turns[i + 1] != 0.0:
                arc_len = radii[i + 1] * abs(turns[i + 1])
                kappa = math.copysign(1.0 / radii[i + 1], turns[i + 1])
                pieces.append(("arc", start + length * direction, hd, arc_len, kappa))
        return pieces

    def at(self, t_s: float) -> np.ndarray:
        s = self.speed_mps * max(t_s, 0.0)
        last = len(self._pieces) - 1
        for idx, piece in enumerate(self._pieces):
            if s <= piece[3] or idx == last:  # the last leg extends straight on
                break
            s -= piece[3]
        kind, p0, hd, _, kappa = piece
        if kind == "line":
            return np.array(
                [
                    p0[0] + s * math.cos(hd),
                    p0[1] + s * math.sin(hd),
                    wrap_angle(hd),
                    self.speed_mps,
                    0.0,
                ]
            )
        th = hd + kappa * s
        r = 1.0 / kappa
        return np.array(
            [
                p0[0] + r * (math.sin(th) - math.sin(hd)),
                p0[1] - r * (math.cos(th) - math.cos(hd)),
                wrap_angle(th),
                self.speed_mps,
                kappa * self.speed_mps,
            ]
        )


Trajectory = Circle | Lemniscate | Line | Waypoints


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
