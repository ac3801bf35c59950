"""The layouts, declared before any data is logged, and the entity paths they show.

Episode view (application id ``dualres``): the two camera images (the left one of a one-camera
log) with gaze and fovea box on the left, the networks' inputs under them; speed against the threshold, the label lanes (fast/slow,
failure/recovery, a rollout's branch), robot plots and task events on the right. The summary of an
annotation run has its own application id (``dualres-summary``), so its layout stays its own.
"""

from __future__ import annotations

import rerun.blueprint as rrb

APPLICATION_ID = "dualres"
SUMMARY_APPLICATION_ID = "dualres-summary"

# timelines
STEP = "step"  # sequence: step index on the episode's step grid
LOG_TIME = "log_time"  # timestamp: the message's log time

# entity paths of the episode view
CAMERA = "/camera/{eye}"  # {eye} = left | right
IMAGE = "/camera/{eye}/image"  # EncodedImage (JPEG bytes of the log)
GAZE = "/camera/{eye}/gaze"  # Points2D, full-resolution pixels
FOVEA_BOX = "/camera/{eye}/fovea"  # Boxes2D, 142x120, coloured fast/slow
PREDICTED_GAZE = "/camera/{eye}/predicted_gaze"  # Points2D (rollouts)
FOVEA_CROP = "/network/fovea/{eye}"  # Image 120x142
PERIPHERY = "/network/periphery/{eye}"  # Image 72x128
SPEED = "/speed/value"  # Scalars, mm per step
SPEED_FAST_SLOW = "/speed/fast_slow"  # SeriesPoints coloured per step
THRESHOLD = "/speed/threshold"  # Scalars, mm per step
SHIFTS = "/speed/shifts"  # SeriesPoints at each fast<->slow change
MOTION_LABEL = "/labels/motion"  # StateChange fast | slow
WINDOWS = "/labels/windows"  # StateChange failure | recovery
RECOVERY_STEPS_LEFT = "/labels/recovery_steps_left"  # Scalars
BRANCH = "/rollout/branch"  # StateChange fast | slow | recovery
ROLLOUT_SERIES = "/rollout/series"  # recovery_count, probabilities, gaze error
JOINTS = "/robot/joints"  # Scalars (J per row), rad
GRIPPER = "/robot/gripper"  # command (0/1), opening (mm)
EVENTS = "/events"  # TextLog: task events and notes
NOTES = "/notes"  # TextDocument: what is missing from this view

FAST_COLOR = 0xE53935FF  # red: fast, coarse motion
SLOW_COLOR = 0x1E88E5FF  # blue: slow, precise motion
UNLABELLED_COLOR = 0xBDBDBDFF
FAILURE_COLOR = 0xFB8C00FF
RECOVERY_COLOR = 0x8E24AAFF
GAZE_COLOR = 0x00E676FF
PREDICTED_GAZE_COLOR = 0xFFEA00FF

MM_PER_M = 1000.0  # the data are in m; speeds, thresholds and openings are shown in mm


def eye_path(template: str, eye: str) -> str:
    return template.format(eye=eye)


def episode_blueprint(
    network_stride: int = 10, cameras: tuple[str, ...] = ("left", "right")
) -> rrb.Blueprint:
    """The episode layout of a log with ``cameras`` (``Episode.cameras``: a one-camera log's
    has the left views only); the network views say on which steps their images were computed."""
    every = "" if network_stride == 1 else f" (1/{network_stride})"
    if network_stride == 0:
        every = " (off)"
    camera_views = rrb.Horizontal(
        *(rrb.Spatial2DView(origin=eye_path(CAMERA, eye), name=f"{eye} camera") for eye in cameras)
    )
    network = rrb.Horizontal(
        *(
            rrb.Spatial2DView(origin=eye_path(template, eye), name=f"{name} {eye}{every}")
            for template, name in ((FOVEA_CROP, "fovea"), (PERIPHERY, "periphery"))
            for eye in cameras
        )
    )
    plots = rrb.Vertical(
        rrb.TimeSeriesView(
            origin="/speed",
            name="end-effector speed (mm/step) vs threshold",
            plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
        ),
        rrb.StateTimelineView(
            origin="/",
            contents=[MOTION_LABEL, WINDOWS, BRANCH],
            name="fast/slow, failure/recovery, branch",
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(
                origin=JOINTS, name="joint positions (rad if revolute, m if prismatic)"
            ),
            rrb.TimeSeriesView(origin=GRIPPER, name="gripper"),
            rrb.TimeSeriesView(
                origin="/",
                contents=[RECOVERY_STEPS_LEFT, f"{ROLLOUT_SERIES}/**"],
                name="recovery / rollout",
            ),
        ),
        rrb.Tabs(
            rrb.TextLogView(origin=EVENTS, name="task events"),
            rrb.TextDocumentView(origin=NOTES, name="notes"),
        ),
        row_shares=[3, 2, 3, 2],
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(camera_views, network, row_shares=[3, 2]),
            plots,
            column_shares=[3, 2],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=STEP, state="collapsed", fps=10.0),
    )


# entity paths of the summary view
HISTOGRAM = "/summary/speed_histogram"  # BarChart, counts per speed bin (mm/step)
DENSITY = "/summary/density"  # Scalars on the speed timeline: histogram density and the GMM
THRESHOLDS = "/summary/thresholds"  # Scalars spikes at each threshold rule
FIG10 = "/summary/fig10/{rule}"  # Image: rows = episodes, columns = steps
SUMMARY_TABLE = "/summary/table"  # TextDocument: episodes, thresholds, counts
SPEED_AXIS = "speed_um_per_step"  # sequence timeline of the summary: speed bin centre, µm/step


def fig10_path(rule: str) -> str:
    """Entity path of one threshold rule's Fig. 10 image ("mu1+sigma1" -> .../mu1_plus_sigma1)."""
    safe = rule.replace("+", "_plus_").replace("/", "_over_").replace("-", "_minus_")
    return FIG10.format(rule=safe)


def summary_blueprint(rules: list[str]) -> rrb.Blueprint:
    fig10 = rrb.Vertical(
        *(rrb.Spatial2DView(origin=fig10_path(rule), name=f"fast/slow at {rule}") for rule in rules)
    )
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.TimeSeriesView(
                    origin="/summary",
                    contents=[f"{DENSITY}/**", f"{THRESHOLDS}/**"],
                    name="speed density, fitted Gaussians and thresholds (x: µm/step)",
                    axis_x=rrb.TimeAxis(
                        view_range=rrb.TimeRange(
                            start=rrb.TimeRangeBoundary.absolute(seq=0),
                            end=rrb.TimeRangeBoundary.infinite(),
                        )
                    ),
                    plot_legend=rrb.PlotLegend(corner=rrb.Corner2D.RightTop),
                ),
                rrb.BarChartView(origin=HISTOGRAM, name="speed histogram (mm/step)"),
                rrb.TextDocumentView(origin=SUMMARY_TABLE, name="episodes and thresholds"),
                row_shares=[3, 2, 2],
            ),
            fig10,
            column_shares=[2, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=SPEED_AXIS, state="collapsed"),
    )
