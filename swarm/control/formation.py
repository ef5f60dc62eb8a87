"""Time-gap formation (maths §2): a follower's reference is its predecessor's broadcast.

UAV i at tick k tracks UAV i-1's broadcast state (x, y, theta, v, omega) of tick k - D.
The buffer also bridges lost messages: a missing state is dead-reckoned from the nearest
earlier one with its commanded speeds (the unicycle's closed form, eq 1).

Before tick D the predecessor has no broadcast of tick k - D: its history is its first state
flown backwards along its heading at the cruise speed (:func:`startup_history`), so that the
reference moves on from tick 0 and does not step at k = D.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.model.unicycle import unicycle_exact, wrap_angle


@dataclass(frozen=True)
class BufferedReference:
    """A reference (5,) [m, m, rad, m/s, rad/s] with how it was obtained.

    source_tick: tick of the broadcast it came from; predicted_ticks: how many samples it was
    dead-reckoned over (0 = received as is).
    """

    ref: np.ndarray
    source_tick: int
    predicted_ticks: int


EVICT_BATCH = 32


def fly_state(s: np.ndarray, t_s: float) -> np.ndarray:
    """The broadcast state s (5,) flown ``t_s`` [s] along its arc at its own speeds (eq 1,
    closed form; t_s < 0 runs it back), speeds kept."""
    pose = unicycle_exact(s[:3], s[3], s[4], t_s)
    return np.array([pose[0], pose[1], wrap_angle(pose[2]), s[3], s[4]])


def startup_history(first: np.ndarray, ticks_back: int, dt_s: float, v_mps: float) -> np.ndarray:
    """The predecessor's state (5,) ``ticks_back`` samples before its ``first`` broadcast
    (5,), before the run began: flown backwards along its first heading at ``v_mps`` (straight,
    turn rate 0), pose - ticks_back * dt_s * v_mps * (cos theta, sin theta), speeds (v_mps, 0).

    Holding the first state instead (the reference standing still for D ticks, then moving)
    pulled a follower onto its predecessor: 11.6 m closest approach with five UAVs on the
    paper's circle, 23.45 m with this history (measured, tests/test_startup.py)."""
    th = float(first[2])
    back = int(ticks_back) * float(dt_s) * float(v_mps)
    return np.array([first[0] - back * np.cos(th), first[1] - back * np.sin(th), th, v_mps, 0.0])


class PredecessorBuffer:
    """The last ``capacity`` broadcast states of one predecessor (up to ``EVICT_BATCH`` more),
    keyed by tick."""

    def __init__(
        self,
        time_gap_ticks: int,
        dt_s: float,
        capacity: int = 256,
        cruise_mps: float | None = None,
    ) -> None:
        """``cruise_mps``: the speed of the start-up history (:func:`startup_history`); None:
        the speed of the predecessor's first broadcast (its command of tick 0)."""
        self.gap = int(time_gap_ticks)
        self.cruise_mps = None if cruise_mps is None else float(cruise_mps)
        self.dt_s = float(dt_s)
        self.capacity = max(int(capacity), self.gap + 2)
        self._states: dict[int, np.ndarray] = {}
        self._flown: dict[int, tuple[float, float]] = {}  # speeds of lost states, if known
        self.latest_tick = -1

    def __len__(self) -> int:
        return len(self._states)

    def clear(self) -> None:
        """Forget everything (the chain re-linked to another predecessor)."""
        self._states.clear()
        self._flown.clear()
        self.latest_tick = -1

    def push(self, tick: int, state: np.ndarray) -> None:
        """Store the broadcast (5,) [x_m, y_m, theta_rad, v_mps, omega_radps] of ``tick``."""
        self._states[int(tick)] = np.asarray(state, dtype=float).copy()
        self.latest_tick = max(self.latest_tick, int(tick))
        # The oldest ones go EVICT_BATCH at a time: sorting the full buffer at every push
        # (every tick of a follower, once the buffer is full) cost more than the push.
        if len(self._states) > self.capacity + EVICT_BATCH:
            for old in sorted(self._states)[: len(self._states) - self.capacity]:
                del self._states[old]

    def correct_speeds(self, tick: int, v_mps: float, omega_radps: float) -> None:
        """The speeds really flown over ``tick`` (the broadcast ones were the commanded ones,
        and the plant applied others because the command was lost)."""
        if int(tick) in self._states:
            self._states[int(tick)][3:5] = (v_mps, omega_radps)
        else:  # the state itself was lost: its speeds are known all the same
            self._flown[int(tick)] = (float(v_mps), float(omega_radps))
            for old in [t for t in self._flown if t < int(tick) - self.capacity]:
                del self._flown[old]

    def state(self, tick: int) -> np.ndarray:
        """The broadcast (5,) of ``tick`` (KeyError if it was not received)."""
        return self._states[int(tick)]

    def has(self, tick: int) -> bool:
        return int(tick) in self._states

    def upcoming(self, k: int, n: int) -> list[np.ndarray]:
        """The broadcasts that are the references of ticks k+1, k+2, .. (at most n), as long
        as they were received: the states of wanted_tick(k+1), wanted_tick(k+2), .."""
        st, rows = self._states, []
        for j in range(int(k) + 1 - self.gap, int(k) + 1 - self.gap + int(n)):
            # before tick 0: the start-up history, once tick 0's state is here
            s = st.get(j) if j >= 0 else (self._history(st[0], -j) if 0 in st else None)
            if s is None:
                break
            rows.append(s)
        return rows

    def _history(self, s0: np.ndarray, ticks_back: int) -> np.ndarray:
        """The start-up history ``ticks_back`` samples before the state of tick 0, ``s0``."""
        v = float(s0[3]) if self.cruise_mps is None else self.cruise_mps
        return startup_history(s0, ticks_back, self.dt_s, v)

    def wanted_tick(self, k: int) -> int:
        """The tick whose state the reference at tick k needs: k - D, or 0 before tick D (the
        start-up history is run back from tick 0's state)."""
        return max(int(k) - self.gap, 0)

    def reference(self, k: int) -> BufferedReference | None:
        """Reference for tick k, dead-reckoned if its state is missing; None if empty."""
        if not self._states:
            return None
        if int(k) < self.gap:  # before tick D: the predecessor's history before tick 0
            return self._startup_reference(int(k) - self.gap)
        j = self.wanted_tick(k)
        if j in self._states:
            return BufferedReference(self._states[j], j, 0)
        earlier = [t for t in self._states if t < j]
        if not earlier:
            first = min(self._states)
            # Joined or re-linked mid-run: the first broadcast is newer than tick k - D. Run it
            # back along its arc rather than chase the predecessor's current pose (that closes
            # the time gap: 3 m separation measured on a rejoin).
            ref = fly_state(self._states[first], (j - first) * self.dt_s)
            return BufferedReference(ref, first, first - j)
        j0 = max(earlier)
        return BufferedReference(fly_state(self._states[j0], (j - j0) * self.dt_s), j0, j - j0)

    def _startup_reference(self, j: int) -> BufferedReference:
        """The reference of tick j = k - D < 0 (k < D): the state of tick 0 run back -j samples
        (:func:`startup_history`). Tick 0's state is received as a rule; if it was lost, it is
        the first state received run back to tick 0 along its arc (as for a mid-run link) and
        counts as dead-reckoned over those samples."""
        first = min(self._states)
        s0 = self._states[first]
        if first > 0:
            s0 = fly_state(s0, -first * self.dt_s)
        return BufferedReference(self._history(s0, -j), first, max(first, 0))


MAX_BRIDGE_TICKS = 8  # 4 s at the paper's dt; longer: plain dead reckoning (safe mode by then)


def applied_speeds(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[float, float]:
    """(v, omega) of the unicycle arc from pose ``a`` to pose ``b`` in ``dt_s`` (eq 1 inverted)."""
    dth = float(wrap_angle(b[2] - a[2]))
    chord = float(np.hypot(b[0] - a[0], b[1] - a[1]))
    arc = chord if abs(dth) < 1e-9 else chord * dth / (2.0 * math.sin(dth / 2.0))
    return arc / dt_s, dth / dt_s


def hermite_pose(a: np.ndarray, b: np.ndarray, span_s: float, f: float) -> np.ndarray:
    """The pose (3,) at fraction f in [0, 1] between the states a and b (5,) ``span_s`` apart:
    a cubic Hermite curve through both positions with both headings as tangents (speed: the
    arc's), heading along the curve. One unicycle arc cannot match both end headings when the
    predecessor manoeuvred in between (1.6 m off over a 1.5 s gap, measured)."""
    v, _ = applied_speeds(a, b, span_s)
    # math's (the C library's) trigonometry, as the compiled batch bridge (swarm.control.kernels)
    # calls: numpy's own SIMD sin/cos may differ by an ulp, and a batched run must equal this.
    m0 = v * span_s * np.array([math.cos(a[2]), math.sin(a[2])])
    m1 = v * span_s * np.array([math.cos(b[2]), math.sin(b[2])])
    p0, p1 = np.asarray(a[:2], dtype=float), np.asarray(b[:2], dtype=float)
    f2, f3 = f * f, f * f * f
    pos = (2 * f3 - 3 * f2 + 1) * p0 + (f3 - 2 * f2 + f) * m0 + (-2 * f3 + 3 * f2) * p1
    pos = pos + (f3 - f2) * m1
    tangent = (6 * f2 - 6 * f) * (p0 - p1) + (3 * f2 - 4 * f + 1) * m0 + (3 * f2 - 2 * f) * m1
    if np.hypot(*tangent) < 1e-9:  # standing still: interpolate the heading
        theta = a[2] + f * wrap_angle(b[2] - a[2])
    else:
        theta = math.atan2(tangent[1], tangent[0])
    return np.array([pos[0], pos[1], wrap_angle(theta)])


class BridgingBuffer(PredecessorBuffer):
    """The predecessor buffer, bridging a lost state better than plain dead reckoning.

    The follower lags its predecessor by D ticks, so when the state of tick j = k - D is lost
    the states of j + 1 .. k - 1 have usually arrived: the pose is interpolated on a Hermite
    curve (:func:`hermite_pose`) between the nearest received states before and after j, and
    the speeds are the ones flown if a later broadcast said so, else interpolated linearly.
    With nothing after j, it is dead-reckoned from the last state with its commanded speeds
    corrected by the disturbance seen on the latest pair of consecutive states
    (:meth:`disturbance_seen`).
    Plain dead reckoning lets the disturbance observer mistake the prediction error for a
    disturbance and amplify it down the chain (measured under 30 % loss: see tests/test_faults).
    """

    def disturbance_seen(self, tick: int) -> tuple[float, float]:
        """The predecessor's applied minus commanded (v [m/s], omega [rad/s]) over the latest
        tick t < ``tick`` whose states t and t + 1 both arrived (within MAX_BRIDGE_TICKS), or
        zero: the disturbance changes slowly, one lost state should not lose its estimate."""
        st = self._states
        for t in range(int(tick) - 1, int(tick) - 1 - MAX_BRIDGE_TICKS, -1):
            if t in st and t + 1 in st:
                v, w = applied_speeds(st[t], st[t + 1], self.dt_s)
                return v - float(st[t][3]), w - float(st[t][4])
        return 0.0, 0.0

    def reference(self, k: int) -> BufferedReference | None:
        st, j = self._states, self.wanted_tick(k)
        if not st or j in st:  # received (every tick without loss): no scan of the buffer
            return super().reference(k)
        before = [t for t in st if t < j]
        if not before:
            return super().reference(k)
        j0 = max(before)
        a, dt = st[j0], self.dt_s
        after = [t for t in st if t > j]
        if not after and j - j0 > MAX_BRIDGE_TICKS:  # silent (dead?) predecessor: plain DR
            return super().reference(k)
        if after:
            j1 = min(after)
            b = st[j1]
            f = (j - j0) / (j1 - j0)
            pose = hermite_pose(a, b, (j1 - j0) * dt, f)
            vw = np.array(self._flown[j]) if j in self._flown else (1.0 - f) * a[3:5] + f * b[3:5]
        else:
            dv, dw = self.disturbance_seen(j0)
            v, w = float(a[3]) + dv, float(a[4]) + dw
            pose = unicycle_exact(a[:3], v, w, (j - j0) * dt)
            vw = np.array(self._flown[j]) if j in self._flown else np.array([v, w])
        return BufferedReference(np.r_[pose[0], pose[1], wrap_angle(pose[2]), vw], j0, j - j0)
