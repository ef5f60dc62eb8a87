"""Rerun view of a run: the only module (with `swarm.viz.replay`) that imports rerun.

Entities (timelines `tick` (sequence) and `sim_time` (duration, s)):
- `/map/reference` the leader's reference path (static line strip), `/map/uav<id>/path` each
  UAV's whole trajectory (static line strip), `/map/uav<id>/pose` (point) and
  `/map/uav<id>/heading` (arrow) per tick, `/map/links` the formation links per tick;
- `/errors/{xe,ye,thetae}/uav<id>` tracking errors, `/inputs/{v,omega}/uav<id>` the commanded
  inputs (paper Figs 7, 10), `/disturbance/{v,omega}/uav<id>/{d,d_hat}`,
  `/solver/{iterations,residual,solve_time_ms}/uav<id>`;
- `/network/state<j>` the network's state trajectory of one tick on the `nn_iteration`
  timeline (paper Fig 9), and on `sim_time` within that tick (iteration i of n at
  t_k + i dt / n), so the tab has data on the timeline the viewer opens on.

The blueprint opens the viewer on `sim_time` (`TIMELINE`) and draws the map y-up (x east,
y north, as the paper's figures): Rerun's 2-D views are y-down unless told otherwise, so the
map view's axes are set to Right-Up-Back and `/map` carries the same `ViewCoordinates`.

`log_recording` sends a whole recording in bulk (`rr.send_columns`); `LiveViz` logs message by
message while a swarm runs (`swarm record --viewer`).
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm.wire import messages as msg

__all__ = ["APP_ID", "MAP_AXES", "TIMELINE", "LiveViz", "blueprint", "log_recording"]

APP_ID = "swarm"
TIMELINE = "sim_time"  # the timeline the viewer opens on (not `nn_iteration`: Fig 9's alone)
MAP_AXES = rr.components.ViewCoordinates.RUB  # x right (east), y up (north)

_PALETTE = np.array(
    [
        [31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
        [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207],
    ],
    dtype=np.uint8,
)  # fmt: skip


def color(index: int) -> list[int]:
    return [*_PALETTE[index % len(_PALETTE)].tolist(), 255]


def blueprint() -> rrb.Blueprint:
    """Map on the left; tabs of time series on the right."""

    def ts(origin: str, name: str) -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(origin=origin, name=name)

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(
                origin="/map", name="Map",
                spatial_information=rrb.SpatialInformation.from_fields(axes=MAP_AXES),
            ),
            rrb.Tabs(
                rrb.Vertical(
                    ts("/errors/xe", "x_e [m]"), ts("/errors/ye", "y_e [m]"),
                    ts("/errors/thetae", "theta_e [rad]"), name="Tracking errors",
                ),
                rrb.Vertical(
                    ts("/inputs/v", "v [m/s]"), ts("/inputs/omega", "omega [rad/s]"),
                    name="Inputs v, omega",
                ),
                rrb.Vertical(
                    ts("/disturbance/v", "d_v, d_hat_v [m/s]"),
                    ts("/disturbance/omega", "d_omega, d_hat_omega [rad/s]"),
                    name="Disturbance",
                ),
                rrb.Vertical(
                    ts("/solver/iterations", "iterations"), ts("/solver/residual", "residual"),
                    ts("/solver/solve_time_ms", "solve time [ms]"), name="Solver",
                ),
                rrb.TimeSeriesView(origin="/network", name="Network state (Fig 9)"),
            ),
            column_shares=[1, 1],
        ),
        rrb.TimePanel(timeline=TIMELINE),
        collapse_panels=False,
    )  # fmt: skip


def _times(ticks: np.ndarray, dt: float) -> list:
    return [
        rr.TimeColumn(TIMELINE, duration=ticks.astype(np.float64) * dt),
        rr.TimeColumn("tick", sequence=ticks.astype(np.int64)),
    ]


def _series(path: str, ticks: np.ndarray, dt: float, values: np.ndarray) -> None:
    ok = np.isfinite(values)
    if ok.any():
        rr.send_columns(
            path, indexes=_times(ticks[ok], dt), columns=rr.Scalars.columns(scalars=values[ok])
        )


def _static_names(rec) -> None:
    for j, uid in enumerate(rec.uav_ids):
        c = color(j)
        for group in ("errors/xe", "errors/ye", "errors/thetae", "inputs/v", "inputs/omega",
                      "solver/iterations", "solver/residual", "solver/solve_time_ms"):  # fmt: skip
            rr.log(
                f"/{group}/uav{uid}", rr.SeriesLines(colors=[c], names=[f"UAV {uid}"]), static=True
            )
        for comp in ("v", "omega"):
            base = f"/disturbance/{comp}/uav{uid}"
            rr.log(f"{base}/d", rr.SeriesLines(colors=[c], names=[f"d UAV {uid}"]), static=True)
            rr.log(
                f"{base}/d_hat",
                rr.SeriesPoints(colors=[c], names=[f"d_hat UAV {uid}"], marker_sizes=[1.5]),
                static=True,
            )


def log_recording(rec) -> None:
    """Send a `swarm.recording.outputs.Recording` to the current Rerun recording, in bulk."""
    dt = rec.dt_s or 1.0
    k = rec.ticks
    ticks = np.arange(k)
    kp = rec.pose.shape[0]
    pose = rec.pose if kp and np.isfinite(rec.pose[..., 0]).any() else rec.meas
    pticks = np.arange(pose.shape[0])
    _static_names(rec)
    rr.log("/map", rr.ViewCoordinates(MAP_AXES), static=True)
    # reference path: the leader's (first UAV's) reference positions
    if rec.uav_ids:
        ref = rec.ref[:, 0, :2]
        ref = ref[np.isfinite(ref).all(axis=1)]
        if len(ref) > 1:
            rr.log(
                "/map/reference",
                rr.LineStrips2D([ref], colors=[[160, 160, 160, 255]], radii=[0.8]),
                static=True,
            )
    for j, uid in enumerate(rec.uav_ids):
        c = color(j)
        xy = pose[:, j, :2]
        ok = np.isfinite(xy).all(axis=1)
        if ok.sum() > 1:
            rr.log(
                f"/map/uav{uid}/path",
                rr.LineStrips2D([xy[ok]], colors=[c], radii=[0.5]),
                static=True,
            )
        if ok.any():
            th = pose[ok, j, 2]
            tk = pticks[ok]
            rr.send_columns(
                f"/map/uav{uid}/pose", indexes=_times(tk, dt),
                columns=rr.Points2D.columns(positions=xy[ok], radii=np.full(ok.sum(), 3.0)),
            )  # fmt: skip
            rr.log(
                f"/map/uav{uid}/pose",
                rr.Points2D.from_fields(colors=[c], labels=[f"UAV {uid}"]),
                static=True,
            )
            vec = 15.0 * np.c_[np.cos(th), np.sin(th)]
            rr.send_columns(
                f"/map/uav{uid}/heading", indexes=_times(tk, dt),
                columns=rr.Arrows2D.columns(origins=xy[ok], vectors=vec),
            )  # fmt: skip
            rr.log(f"/map/uav{uid}/heading", rr.Arrows2D.from_fields(colors=[c]), static=True)
        e = rec.err[:, j]
        for i, name in enumerate(("xe", "ye", "thetae")):
            _series(f"/errors/{name}/uav{uid}", ticks, dt, e[:, i])
        for i, name in enumerate(("v", "omega")):
            _series(f"/inputs/{name}/uav{uid}", ticks, dt, rec.cmd[:, j, i])
            _series(f"/disturbance/{name}/uav{uid}/d", ticks, dt, rec.d[:k, j, i])
            _series(f"/disturbance/{name}/uav{uid}/d_hat", ticks, dt, rec.d_hat[:, j, i])
        _series(f"/solver/iterations/uav{uid}", ticks, dt, rec.iterations[:, j])
        _series(f"/solver/residual/uav{uid}", ticks, dt, rec.residual[:, j])
        _series(f"/solver/solve_time_ms/uav{uid}", ticks, dt, rec.solve_time_s[:, j] * 1e3)
    _log_links(rec, pose, dt)
    if rec.trace is not None and rec.trace.size:
        n_it = rec.trace.shape[0]
        it = np.arange(n_it, dtype=np.int64)
        t_k = (rec.trace_tick or 0) * dt
        indexes = [
            rr.TimeColumn("nn_iteration", sequence=it),
            rr.TimeColumn(TIMELINE, duration=t_k + it * (dt / max(n_it, 1))),
        ]
        for s in range(rec.trace.shape[1]):
            rr.send_columns(
                f"/network/state{s}", indexes=indexes,
                columns=rr.Scalars.columns(scalars=rec.trace[:, s]),
            )  # fmt: skip


def _chain(rec) -> list[tuple[int, int]]:
    """(follower, predecessor) pairs of the last topology (or of the AgentStates)."""
    if rec.topologies:
        return [
            (ln.uav_id, ln.predecessor_id) for ln in rec.topologies[-1].links if ln.predecessor_id
        ]
    ids = rec.uav_ids
    return [(ids[i], ids[i - 1]) for i in range(1, len(ids))]


def _as_path(links: list[tuple[int, int]]) -> list[int] | None:
    """Column order head -> tail if the (follower, predecessor) links form one chain."""
    succ = {pred: fol for fol, pred in links}
    if len(succ) != len(links):
        return None
    heads = set(succ) - {fol for fol, _ in links}
    if len(heads) != 1:
        return None
    order = [heads.pop()]
    while order[-1] in succ and len(order) <= len(links):
        order.append(succ[order[-1]])
    return order if len(order) == len(links) + 1 else None


def _log_links(rec, pose: np.ndarray, dt: float) -> None:
    col = {u: j for j, u in enumerate(rec.uav_ids)}
    links = [(col[a], col[b]) for a, b in _chain(rec) if a in col and b in col]
    if not links:
        return
    path = _as_path(links)
    if path is not None:  # a chain: one strip through every UAV per tick (cheap to convert)
        strips = pose[:, path, :2][:, None]  # (K, 1, N points, 2)
    else:
        a, b = np.array(links).T
        strips = np.stack([pose[:, a, :2], pose[:, b, :2]], axis=2)  # (K, L, 2 points, 2)
    ok = np.isfinite(strips).all(axis=(1, 2, 3))
    if not ok.any():
        return
    tk = np.arange(pose.shape[0])[ok]
    per_row = strips.shape[1]
    flat = strips[ok].reshape(-1, strips.shape[2], 2)
    rr.send_columns(
        "/map/links", indexes=_times(tk, dt),
        columns=rr.LineStrips2D.columns(strips=list(flat)).partition([per_row] * len(tk)),
    )  # fmt: skip
    rr.log(
        "/map/links",
        rr.LineStrips2D.from_fields(colors=[[120, 120, 120, 180]], radii=[0.3]),
        static=True,
    )


class LiveViz:
    """Logs messages as they arrive (the recorder's `--viewer` / `--rerun-url`)."""

    def __init__(
        self, run_id: str, *, spawn: bool = False, url: str | None = None, save: str | None = None
    ) -> None:
        self.stream = rr.RecordingStream(APP_ID, recording_id=run_id)
        bp = blueprint()
        if save:
            self.stream.save(save, default_blueprint=bp)
        elif url:
            self.stream.connect_grpc(url, default_blueprint=bp)
        elif spawn:
            self.stream.spawn(default_blueprint=bp)
        self.stream.log("/map", rr.ViewCoordinates(MAP_AXES), static=True)
        self._index: dict[int, int] = {}
        self._paths: dict[int, list[np.ndarray]] = {}

    def _time(self, header) -> None:
        self.stream.set_time(TIMELINE, duration=header.stamp_ns * 1e-9)
        self.stream.set_time("tick", sequence=int(header.tick))

    def _color(self, uid: int) -> list[int]:
        return color(self._index.setdefault(uid, len(self._index)))

    def log_message(self, topic: str, m) -> None:
        s = self.stream
        if isinstance(m, msg.Measurement):
            uid = m.header.uav_id
            self._time(m.header)
            c = self._color(uid)
            s.log(
                f"/map/uav{uid}/pose",
                rr.Points2D([[m.x_m, m.y_m]], colors=[c], radii=[3.0], labels=[f"UAV {uid}"]),
            )
            vec = [[15 * np.cos(m.theta_rad), 15 * np.sin(m.theta_rad)]]
            s.log(
                f"/map/uav{uid}/heading",
                rr.Arrows2D(origins=[[m.x_m, m.y_m]], vectors=vec, colors=[c]),
            )
            path = self._paths.setdefault(uid, [])
            path.append(np.array([m.x_m, m.y_m]))
            if len(path) % 10 == 0 and len(path) > 1:
                s.log(
                    f"/map/uav{uid}/path",
                    rr.LineStrips2D([np.array(path)], colors=[c], radii=[0.5]),
                )
        elif isinstance(m, msg.Telemetry):
            uid = m.header.uav_id
            self._time(m.header)
            s.log(f"/errors/xe/uav{uid}", rr.Scalars(m.error.xe_m))
            s.log(f"/errors/ye/uav{uid}", rr.Scalars(m.error.ye_m))
            s.log(f"/errors/thetae/uav{uid}", rr.Scalars(m.error.thetae_rad))
            s.log(f"/disturbance/v/uav{uid}/d_hat", rr.Scalars(m.d_hat[0]))
            s.log(f"/disturbance/omega/uav{uid}/d_hat", rr.Scalars(m.d_hat[1]))
            s.log(f"/solver/iterations/uav{uid}", rr.Scalars(float(m.solver_iterations)))
            s.log(f"/solver/residual/uav{uid}", rr.Scalars(m.solver_residual))
            s.log(f"/solver/solve_time_ms/uav{uid}", rr.Scalars(m.solve_time_ns * 1e-6))
        elif isinstance(m, msg.Command):
            uid = m.header.uav_id
            self._time(m.header)
            s.log(f"/inputs/v/uav{uid}", rr.Scalars(m.v_mps))
            s.log(f"/inputs/omega/uav{uid}", rr.Scalars(m.omega_radps))
        elif isinstance(m, msg.PlantState):
            self._time(m.header)
            for t in m.uavs:
                s.log(f"/disturbance/v/uav{t.uav_id}/d", rr.Scalars(t.d_v))
                s.log(f"/disturbance/omega/uav{t.uav_id}/d", rr.Scalars(t.d_omega))

    def close(self) -> None:
        """Flush and disconnect (closes a saved file)."""
        self.stream.flush()
        self.stream.disconnect()
