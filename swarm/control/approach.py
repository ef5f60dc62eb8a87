"""Far from its reference, a UAV flies a nonlinear tracking law instead of the MPC.

The MPC's error model (eq 4-5) is linearised at zero error. Its neglected terms grow with the
error: in the along-track channel the turn couples in as -u_2 y_e (the exact kinematics are
x_e' = omega y_e - v + v_r cos(theta_e), maths §3), which is 40 m/s at y_e = 50 m and a turn
0.8 rad/s from omega_r, against the 30 m/s the MPC's u_1 may use. Far from the reference the
closed loop (MPC, network and observer alike, with the exact solver too) then has a stable
limit cycle: from 7 of 100 random starts 20-300 m away with any heading, the follower circled
its reference about 47 m off for good (`tests/test_approach.py` keeps such starts). A follower
meets such errors whenever it joins behind a far tail or re-links several places up the chain
(measured: the Docker scaling test once ended with one stuck 40 m off).

Beyond ``enter_m`` the UAV therefore flies Kanayama's law (Kanayama, Kimura, Miyazaki, Noguchi,
"A stable tracking control method for an autonomous mobile robot", ICRA 1990), whose Lyapunov
function V = x_e² + y_e² + 2 (1 - cos theta_e) / k_y proves convergence from any error with
|theta_e| < pi (unsaturated):

    v     = v_r cos(theta_e) + k_x x_e
    omega = omega_r + v_r (k_y y_e + k_theta sin(theta_e))

saturated to the vehicle's envelope, until the error is below ``exit_m`` in position and
``exit_heading_rad`` in heading, where the MPC takes over (the hysteresis keeps the two from
chattering at one radius; the MPC alone converged from all of 300 random starts within 25 m
and 0.7 rad). The default gains put the law's small-error lateral poles at 0.6 rad/s, damping
0.8, at the paper's v_r = 15.7 m/s (omega_n = v_r sqrt(k_y), zeta = v_r k_theta / (2 omega_n)).

Measured on the paper's circle, 200 random starts 20-300 m off with any heading, 200 s each:
the MPC alone left 9 circling and settled the rest to 1 m in 18.5 s (median; 90 % within
37.5 s); with the approach law none failed, median 9.0 s, 90 % within 12 s. The paper's own
scenarios never leave the MPC (their largest error is 36 m).

Pure numpy: no zenoh, rerun or mcap import here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from swarm.config.scenario import ApproachSection, VehicleSection


def is_far(e_m: Sequence[float], far_now: bool, cfg: ApproachSection) -> bool:
    """Whether the approach law flies this tick. e_m : (3,) [m, m, rad] the tracking error
    (eq 2); far_now : whether it flew the previous tick (hysteresis)."""
    if not cfg.enabled:
        return False
    dist_m = math.hypot(e_m[0], e_m[1])
    if far_now:
        return not (dist_m < cfg.exit_m and abs(e_m[2]) < cfg.exit_heading_rad)
    return dist_m > cfg.enter_m


def approach_command(
    e_m: Sequence[float],
    v_r_mps: float,
    omega_r_radps: float,
    cfg: ApproachSection,
    vehicle: VehicleSection,
) -> tuple[float, float]:
    """(v [m/s], omega [rad/s]) of Kanayama's law for the tracking error e_m (3,) [m, m, rad]
    and the reference speeds, saturated to the vehicle's envelope."""
    x_e, y_e, th_e = e_m
    v = v_r_mps * math.cos(th_e) + cfg.k_x * x_e
    w = omega_r_radps + v_r_mps * (cfg.k_y * y_e + cfg.k_theta * math.sin(th_e))
    v = min(max(v, vehicle.v_min_mps), vehicle.v_max_mps)
    w = min(max(w, -vehicle.omega_max_radps), vehicle.omega_max_radps)
    return v, w
