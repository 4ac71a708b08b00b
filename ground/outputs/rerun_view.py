"""The live view's sink: a :class:`~ground.outputs.view.SceneBatch` into a Rerun recording.

One timeline, ``sim_time`` (the run's sim seconds), and these entities:

- ``formation/truth`` (every UAV, labelled), ``formation/reported/uavN`` (each
  member's reported position) and ``formation/fix`` (the leader's fix), in
  metres east/north/up from the leader's true position;
- ``fix/error``: the leader's horizontal error (east/north of its fix from its
  truth), with ``fix/sigma1`` and ``fix/sigma3``, the circles of radius sigma_h and
  3 sigma_h its TELEMETRIC_FIX states (it carries sigma_h, not the east/north
  covariance); a circle whose sigma is not finite, or over :data:`SIGMA_DRAWN_M`,
  is not drawn. From above: the formation is nearly coplanar, so its vertical sigma
  is thousands of times its horizontal one and a 3D ellipsoid is a vertical line;
- ``track/truth`` and ``track/fix``: east/north from the run's origin, the whole flight;
- ``error/horizontal/*`` and ``error/vertical/*``: each error (points: a frame
  without a fix is no point) and its 1- and 3-sigma band (NaN there: a gap), each
  panel clipped as the PNG figures are: a value over :data:`CLIP_FACTOR` times the
  median 3 sigma so far is drawn at that ceiling (a start-up's sigma of millions of
  metres would flatten the rest);
- ``link/availability`` (fixes over frames so far) and ``link/lost_slots``;
- ``faults``: each fault window opening and closing, in words.

rerun-sdk is imported here only: the package's ``view`` extra.
"""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np

from ground.outputs.view import SceneBatch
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
#: a series value over this many times the median 3 sigma so far is drawn at that ceiling
CLIP_FACTOR = 5.0
#: points of a sigma circle
CIRCLE_POINTS = 49
#: the view's layout is sent again when a panel's ceiling moved by this factor, once
#: this many frames are in (the start-up's sigma moves the median for its first seconds)
RESCALE = 2.0
RESCALE_AFTER = 50
INF = float("inf")
LEADER = (230, 80, 40)
MEMBER = (40, 120, 230)
FIX = (20, 170, 60)
#: the error red, its sigma blue, as in error.png and consistency.png
ERROR = (214, 39, 40)
SIGMA = (31, 119, 180)
SIGMA3 = (130, 175, 225)


def rerun_sdk() -> Any:
    """The rerun module, or a MissingExtraError saying how to install it."""
    return require("rerun", "view")


def blueprint(members: int = 4, tops: dict[str, float] | None = None) -> Any:
    """The layout: the formation in 3D, the fix's horizontal error and the track from
    above, the errors against their sigma, the link, the faults. ``tops``: the error
    panels' ceilings (``horizontal``, ``vertical``, m), their y axes 0 to a little over."""
    rrb = rerun_sdk().blueprint

    def y_axis(panel: str) -> Any:
        top = (tops or {}).get(panel, float("inf"))
        return rrb.ScalarAxis(range=(0.0, 1.05 * top), zoom_lock=False) if top < INF else None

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
                    rrb.Spatial2DView(
                        origin="fix",
                        name="the leader's horizontal error, east/north (m), 1 and 3 sigma_h",
                        time_ranges=rrb.VisibleTimeRange(
                            TIMELINE,
                            start=rrb.TimeRangeBoundary.cursor_relative(seconds=-10.0),
                            end=rrb.TimeRangeBoundary.cursor_relative(),
                        ),
                    ),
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
                    axis_y=y_axis("horizontal"),
                ),
                rrb.TimeSeriesView(
                    origin="error/vertical",
                    name="vertical error, sigma (m)",
                    time_ranges=history,
                    axis_x=whole,
                    axis_y=y_axis("vertical"),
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


class Ceiling:
    """Where a panel's series are clipped: :data:`CLIP_FACTOR` times the median of the
    3 sigma seen so far (of the errors where no sigma is stated). A median, not a
    quantile: the start-up's few frames of huge sigma never set it."""

    def __init__(self) -> None:
        self._seen: list[np.ndarray] = []
        #: frames taken so far
        self.frames = 0

    def take(self, sigma: np.ndarray, error: np.ndarray) -> float:
        """Add a batch's sigma (its errors when it has none); the ceiling so far, m."""
        self.frames += len(sigma)
        finite = sigma[np.isfinite(sigma)]
        self._seen.append(3.0 * finite if finite.size else np.abs(error[np.isfinite(error)]))
        seen = np.concatenate(self._seen)
        if not seen.size:
            return float("inf")
        self._seen = [seen]
        return CLIP_FACTOR * max(float(np.median(seen)), 1e-9)


class RerunView:
    """Sends scene batches to one Rerun recording (a gRPC server, a file or both)."""

    def __init__(self, recording: Any, sysids: tuple[int, ...]) -> None:
        self.rr = rerun_sdk()
        self.rec = recording
        self.sysids = sysids
        self.batches = 0
        self._ceilings = {"horizontal": Ceiling(), "vertical": Ceiling()}
        self._tops: dict[str, float] = {}  # the ceilings the viewer's axes were set to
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
        rec.log("formation", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(
            "formation/truth", rr.Points3D.from_fields(labels=labels, colors=colors), static=True
        )
        # the track keeps its history on screen: colours, no labels (one per point would be)
        rec.log("track/truth", rr.Points2D.from_fields(colors=colors, radii=[2.0]), static=True)
        rec.log("formation/fix", rr.Points3D.from_fields(colors=[FIX], labels=["fix"]), static=True)
        rec.log("track/fix", rr.Points2D.from_fields(colors=[FIX]), static=True)
        rec.log("fix/error", rr.Points2D.from_fields(colors=[ERROR], radii=[-3.0]), static=True)
        rec.log("fix/sigma1", rr.LineStrips2D.from_fields(colors=[SIGMA]), static=True)
        rec.log("fix/sigma3", rr.LineStrips2D.from_fields(colors=[SIGMA3]), static=True)
        for axis in ("horizontal", "vertical"):
            root = f"error/{axis}"
            rec.log(
                f"{root}/error",
                rr.SeriesPoints(colors=[ERROR], names=[f"{axis} error"], marker_sizes=[1.5]),
                static=True,
            )
            rec.log(
                f"{root}/sigma1", rr.SeriesLines(colors=[SIGMA], names=["1 sigma"]), static=True
            )
            rec.log(
                f"{root}/sigma3", rr.SeriesLines(colors=[SIGMA3], names=["3 sigma"]), static=True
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
            # from above, north up (the 2D view's y is down), centred on the truth
            en = err[:, :2] * np.array([1.0, -1.0])
            points2("fix/error", tf, en)
            points2("track/fix", tf, batch.fix_track[fixed][:, :2] * np.array([1.0, -1.0]))
            sigma_h = batch.sigma_h_m[fixed]
            drawn = np.isfinite(sigma_h) & (3.0 * sigma_h <= SIGMA_DRAWN_M)
            angle = np.linspace(0.0, 2.0 * np.pi, CIRCLE_POINTS)
            unit = np.stack([np.cos(angle), np.sin(angle)], axis=-1)
            for path, k in (("fix/sigma1", 1.0), ("fix/sigma3", 3.0)):
                if drawn.any():
                    rings = k * sigma_h[drawn, None, None] * unit  # around the truth, not the fix
                    strips = rr.LineStrips2D.columns(strips=list(rings))
                    send(path, tf[drawn], strips.partition([1] * int(drawn.sum())))
                if not drawn.all():  # no circle at those frames rather than the last one
                    none = rr.LineStrips2D.columns(strips=[])
                    send(path, tf[~drawn], none.partition([0] * int((~drawn).sum())))
        # NaN where a frame has no fix: the plot shows a gap there, never a joining line
        h_top = self._ceilings["horizontal"].take(batch.sigma_h_m, batch.err_h_m)
        v_top = self._ceilings["vertical"].take(batch.sigma_v_m, batch.err_v_m)
        self._rescale({"horizontal": h_top, "vertical": v_top})
        scalars = {
            "error/horizontal/error": np.minimum(batch.err_h_m, h_top),
            "error/horizontal/sigma1": np.minimum(batch.sigma_h_m, h_top),
            "error/horizontal/sigma3": np.minimum(3.0 * batch.sigma_h_m, h_top),
            "error/vertical/error": np.minimum(batch.err_v_m, v_top),
            "error/vertical/sigma1": np.minimum(batch.sigma_v_m, v_top),
            "error/vertical/sigma3": np.minimum(3.0 * batch.sigma_v_m, v_top),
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

    def _rescale(self, tops: dict[str, float]) -> None:
        """Set the error panels' y axes to their ceilings when one moved by RESCALE or
        more: the values already sent over a new ceiling go off the top (Rerun's own
        range would keep the start-up's millions of metres in view for the whole run)."""

        def moved(panel: str) -> bool:
            old, new = self._tops.get(panel, INF), tops[panel]
            return new < INF and (old == INF or not 1 / RESCALE < new / old < RESCALE)

        if self._ceilings["horizontal"].frames < RESCALE_AFTER:
            return
        if any(moved(p) for p in tops):
            self._tops = dict(tops)
            self.rec.send_blueprint(blueprint(len(self.sysids) - 1, self._tops))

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
