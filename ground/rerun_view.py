"""The live view's sink: a :class:`~ground.view.SceneBatch` into a Rerun recording.

One timeline, ``sim_time`` (the run's sim seconds), and these entities:

- ``formation/truth`` (every UAV, labelled), ``formation/reported/uavN`` (each
  member's reported position) and ``formation/fix`` (the leader's fix), in
  metres east/north/up from the leader's true position;
- ``fix/error``: the leader's fix from its truth (its error vector), with
  ``fix/sigma1`` and ``fix/sigma3``, the ellipsoids its TELEMETRIC_FIX carries
  (the horizontal sigma split evenly between east and north); an ellipsoid
  whose sigma is not finite, or over :data:`SIGMA_DRAWN_M`, is not drawn;
- ``track/truth`` and ``track/fix``: east/north from the run's origin, the whole flight;
- ``error/horizontal/*`` and ``error/vertical/*``: each error (points: a frame
  without a fix is no point) and its 1- and 3-sigma band (NaN there: a gap);
- ``link/availability`` (fixes over frames so far) and ``link/lost_slots``;
- ``faults``: each fault window opening and closing, in words.

rerun-sdk is imported here only: the package's ``view`` extra.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ground.view import SceneBatch
from protocol.extras import require

__all__ = ["ENTITIES", "RerunView", "blueprint", "rerun_sdk", "rrd_rows"]

log = logging.getLogger(__name__)

TIMELINE = "sim_time"
#: the entity paths a view of a run holds (the browser test looks for them)
ENTITIES = (
    "formation/truth",
    "formation/fix",
    "fix/error",
    "fix/sigma1",
    "fix/sigma3",
    "track/truth",
    "track/fix",
    "error/horizontal/error",
    "error/horizontal/sigma1",
    "error/horizontal/sigma3",
    "error/vertical/error",
    "error/vertical/sigma1",
    "error/vertical/sigma3",
    "link/availability",
    "link/lost_slots",
)
#: an ellipsoid with a larger sigma is not drawn (it would set the 3D view's scale)
SIGMA_DRAWN_M = 10_000.0
LEADER = (230, 80, 40)
MEMBER = (40, 120, 230)
FIX = (20, 170, 60)
SIGMA = (20, 170, 60, 90)
SIGMA3 = (200, 160, 20, 60)


def rerun_sdk() -> Any:
    """The rerun module, or a MissingExtraError saying how to install it."""
    return require("rerun", "view")


def blueprint(members: int = 4) -> Any:
    """The layout: the formation and the fix in 3D, the track from above, the errors
    against their sigma, the link, the faults."""
    rrb = rerun_sdk().blueprint
    history = rrb.VisibleTimeRange(
        TIMELINE,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    # the time axis from the run's start to the cursor (Rerun's default follows the cursor)
    whole = rrb.TimeAxis(
        view_range=rrb.TimeRange(
            start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
        )
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Horizontal(
                    rrb.Spatial3DView(origin="formation", name="formation (m from the leader)"),
                    rrb.Spatial3DView(origin="fix", name="the leader's fix (m from its truth)"),
                ),
                rrb.Spatial2DView(
                    origin="track", name="track, east/north (m from the start)", time_ranges=history
                ),
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="error/horizontal",
                    name="horizontal error, sigma (m)",
                    time_ranges=history,
                    axis_x=whole,
                ),
                rrb.TimeSeriesView(
                    origin="error/vertical",
                    name="vertical error, sigma (m)",
                    time_ranges=history,
                    axis_x=whole,
                ),
                rrb.TimeSeriesView(
                    origin="link",
                    name="availability (0 to 1) and lost slots (0 to the members)",
                    time_ranges=history,
                    axis_x=whole,
                    axis_y=rrb.ScalarAxis(range=(-0.1, members + 0.1), zoom_lock=False),
                ),
                rrb.TextLogView(origin="faults", name="faults"),
                row_shares=[3, 3, 2, 2],
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunView:
    """Sends scene batches to one Rerun recording (a gRPC server, a file or both)."""

    def __init__(self, recording: Any, sysids: tuple[int, ...]) -> None:
        self.rr = rerun_sdk()
        self.rec = recording
        self.sysids = sysids
        self.batches = 0
        self._static()

    @classmethod
    def connect(cls, url: str, sysids: tuple[int, ...], *, recording_id: str) -> RerunView:
        """A view logging to the Rerun server at ``url`` (``rerun+http://…/proxy``)."""
        rr = rerun_sdk()
        rec = rr.RecordingStream("telemetric-sitl", recording_id=recording_id)
        rec.connect_grpc(url, default_blueprint=blueprint(len(sysids) - 1))
        return cls(rec, sysids)

    @classmethod
    def to_file(cls, path: str, sysids: tuple[int, ...], *, recording_id: str) -> RerunView:
        """A view written to an .rrd file (Rerun's viewer opens it)."""
        rr = rerun_sdk()
        rec = rr.RecordingStream("telemetric-sitl", recording_id=recording_id)
        rec.save(path, default_blueprint=blueprint(len(sysids) - 1))
        return cls(rec, sysids)

    def _static(self) -> None:
        rr, rec = self.rr, self.rec
        labels = [f"uav{s}" + (" (leader)" if i == 0 else "") for i, s in enumerate(self.sysids)]
        colors = [LEADER] + [MEMBER] * (len(self.sysids) - 1)
        for root in ("formation", "fix"):
            rec.log(root, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "formation/truth", rr.Points3D.from_fields(labels=labels, colors=colors), static=True
        )
        # the track keeps its history on screen: colours, no labels (one per point would be)
        rec.log("track/truth", rr.Points2D.from_fields(colors=colors, radii=[2.0]), static=True)
        rec.log("formation/fix", rr.Points3D.from_fields(colors=[FIX], labels=["fix"]), static=True)
        rec.log("track/fix", rr.Points2D.from_fields(colors=[FIX]), static=True)
        rec.log("fix/error", rr.Points3D.from_fields(colors=[FIX], labels=["fix"]), static=True)
        rec.log("fix/sigma1", rr.Ellipsoids3D.from_fields(colors=[SIGMA]), static=True)
        rec.log("fix/sigma3", rr.Ellipsoids3D.from_fields(colors=[SIGMA3]), static=True)
        for axis in ("horizontal", "vertical"):
            root = f"error/{axis}"
            rec.log(
                f"{root}/error",
                rr.SeriesPoints(colors=[FIX], names=[f"{axis} error"], marker_sizes=[1.5]),
                static=True,
            )
            rec.log(
                f"{root}/sigma1", rr.SeriesLines(colors=[SIGMA[:3]], names=["1 sigma"]), static=True
            )
            rec.log(
                f"{root}/sigma3",
                rr.SeriesLines(colors=[SIGMA3[:3]], names=["3 sigma"]),
                static=True,
            )
        rec.log(
            "link/availability", rr.SeriesLines(colors=[FIX], names=["availability"]), static=True
        )
        rec.log(
            "link/lost_slots",
            rr.SeriesPoints(colors=[(200, 40, 40)], names=["lost slots"], marker_sizes=[2.0]),
            static=True,
        )

    def send(self, batch: SceneBatch) -> None:
        """One batch in a few columnar calls (not one call per frame and entity)."""
        rr, rec = self.rr, self.rec
        t = batch.t_s
        n_uav = len(batch.sysids)

        def send(path: str, times: np.ndarray, columns: Any) -> None:
            rec.send_columns(
                path, indexes=[rr.TimeColumn(TIMELINE, duration=times)], columns=columns
            )

        def points3(path: str, times: np.ndarray, xyz: np.ndarray, per: int = 1) -> None:
            pts = rr.Points3D.columns(positions=xyz.reshape(-1, 3))
            send(path, times, pts.partition([per] * len(times)))

        def points2(path: str, times: np.ndarray, xy: np.ndarray, per: int = 1) -> None:
            pts = rr.Points2D.columns(positions=xy.reshape(-1, 2))
            send(path, times, pts.partition([per] * len(times)))

        points3("formation/truth", t, batch.truth_formation, n_uav)
        # the track from above: north up (Rerun's 2D view has y down)
        en = batch.truth_track[..., :2] * np.array([1.0, -1.0])
        points2("track/truth", t, en, n_uav)
        fixed = batch.available
        if fixed.any():
            tf = t[fixed]
            err = batch.fix_formation[fixed]
            points3("formation/fix", tf, err)
            points3("fix/error", tf, err)
            points2("track/fix", tf, batch.fix_track[fixed][:, :2] * np.array([1.0, -1.0]))
            h = batch.sigma_h_m[fixed] / np.sqrt(2.0)
            half = np.stack([h, h, batch.sigma_v_m[fixed]], axis=-1)
            drawn = np.all(np.isfinite(half) & (3.0 * half <= SIGMA_DRAWN_M), axis=-1)
            for path, k in (("fix/sigma1", 1.0), ("fix/sigma3", 3.0)):
                if drawn.any():
                    shapes = rr.Ellipsoids3D.columns(centers=err[drawn], half_sizes=k * half[drawn])
                    send(path, tf[drawn], shapes.partition([1] * int(drawn.sum())))
                if not drawn.all():  # no ellipsoid at those frames rather than the last one
                    send(
                        path,
                        tf[~drawn],
                        rr.Ellipsoids3D.columns(centers=np.zeros((0, 3))).partition(
                            [0] * int((~drawn).sum())
                        ),
                    )
        # NaN where a frame has no fix: the plot shows a gap there, never a joining line
        scalars = {
            "error/horizontal/error": batch.err_h_m,
            "error/horizontal/sigma1": batch.sigma_h_m,
            "error/horizontal/sigma3": 3.0 * batch.sigma_h_m,
            "error/vertical/error": batch.err_v_m,
            "error/vertical/sigma1": batch.sigma_v_m,
            "error/vertical/sigma3": 3.0 * batch.sigma_v_m,
            "link/availability": batch.availability,
            "link/lost_slots": batch.lost_slots.astype(float),
        }
        for path, values in scalars.items():
            send(path, t, rr.Scalars.columns(scalars=values))
        for sysid, (tb, where) in batch.reported.items():
            points3(f"formation/reported/uav{sysid}", tb, where)
        for mark in batch.marks:
            rec.set_time(TIMELINE, duration=mark.t_s)
            level = rr.TextLogLevel.WARN if mark.opens else rr.TextLogLevel.INFO
            rec.log("faults", rr.TextLog(mark.text, level=level))
        self.batches += 1
        log.debug(
            "view: %d frames sent (batch %d) at wall %.3f, sim %.3f",
            len(t),
            self.batches,
            time.time(),
            float(t[-1]),
        )

    def close(self) -> None:
        """Flush what was sent and let go of the sink."""
        self.rec.flush()
        self.rec.disconnect()


def rrd_rows(path: str) -> dict[str, int]:
    """Rows over time in an .rrd file by entity path (its static data not counted):
    what a viewer that saved it held (the browser test reads the web viewer's)."""
    from rerun.chunk import RrdReader

    out: dict[str, int] = {}
    for chunk in RrdReader(path).store().stream():
        if not chunk.is_static:
            out[chunk.entity_path] = out.get(chunk.entity_path, 0) + chunk.num_rows
    return out
