"""The default rerun layout (blueprint), series styles and the episode text panel.

The choices (sizes, colours, which view shows what) are described in ``docs/viewer.md``; every view's
contents are explicit entity paths or ``/**`` subtrees, because rerun's entity filters match nothing else
(``audio/index-*`` matches no entity).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from vibeact import schema
from vibeact.viz.paths import (
    AUDIO,
    INFO,
    JOINT_PARTS,
    LABEL_QUANTITIES,
    LABELS,
    PREDICTION_QUANTITIES,
    PROBABILITY_QUANTITIES,
    SCENE,
    TIME_TIMELINE,
    audio_path,
    joint_path,
    label_path,
    prediction_path,
    spectrogram_path,
)

Color = tuple[int, int, int]

FINGER_COLORS: dict[str, Color] = {"index": (230, 75, 60), "middle": (60, 160, 230), "ring": (90, 200, 90),
                                   "thumb": (240, 180, 40)}
#: contact points and slip arrows in the 3D view: one colour that neither the rig nor a fingertip uses
CONTACT_COLOR: Color = (255, 0, 200)
CONTACT_RADIUS_M = 0.008
SLIP_ARROW_RADIUS_M = 0.003
#: slip arrow = slip velocity x this: 1 cm of arrow per 2.5 mm/s (the labels' slip speeds reach a few cm/s)
ARROW_SCALE_S = 4.0


@dataclass(frozen=True)
class SeriesStyle:
    """How one kind of series is drawn in every label plot (the same kind looks the same everywhere)."""

    name: str
    color: Color
    width: float
    step: bool = True  # binary signals are held between samples


LABEL_STYLE = SeriesStyle("label", (0, 140, 130), 3.5)
ESTIMATE_STYLE = SeriesStyle("estimate (0/1)", (240, 110, 0), 1.5)
MAGNITUDE_ESTIMATE_STYLE = SeriesStyle("estimate", (240, 110, 0), 1.5, step=False)
PROBABILITY_STYLE = SeriesStyle("probability", (140, 60, 220), 1.5, step=False)

#: units shown in series names and view titles
UNITS = {"slip_magnitude": "m/s", "normal_force": "N"}
QUANTITY_TITLES = {"contact": "contact", "onset": "onset", "slip": "slip", "slip_magnitude": "slip speed",
                   "normal_force": "normal force"}
#: label plots of bounded quantities (0/1, probabilities) reach up to this: the top half is left to the legend
BOUNDED_Y_MAX = 2.0
JOINT_TITLES = {"state": "angles [rad]", "velocity": "velocities [rad/s]", "action": "targets [rad]"}


def style_of(root: str, quantity: str) -> SeriesStyle:
    """The style of ``<root>/<quantity>/<finger>``: labels (and simulated tactile), estimates, probabilities."""
    if root == LABELS:
        return LABEL_STYLE
    if quantity in PROBABILITY_QUANTITIES:
        return PROBABILITY_STYLE
    return MAGNITUDE_ESTIMATE_STYLE if quantity == "slip_magnitude" else ESTIMATE_STYLE


def series_styles(root: str, quantities: Sequence[str]) -> dict[str, dict]:
    """``SeriesLines`` fields of every ``<root>/<quantity>/<finger>`` (name with unit, colour, width, mode)."""
    out = {}
    for q in quantities:
        s = style_of(root, q)
        name = f"{s.name} [{UNITS[q]}]" if q in UNITS else s.name
        for f in schema.FINGERS:
            out[f"{root}/{q}/{f}"] = {"names": [name], "colors": [s.color], "widths": [s.width],
                                      "interpolation_mode": "StepAfter" if s.step else "Linear"}
    return out


def shade(color: Color, k: int, n: int) -> Color:
    """The ``k``-th of ``n`` shades of ``color``, dark (k = 0) to light."""
    t = 0.0 if n <= 1 else k / (n - 1)
    factor = 0.55 + 0.45 * t
    light = 0.45 * t
    return tuple(int(round(min(255.0, c * factor + 255.0 * light * (1 - factor)))) for c in color)


def joint_colors(part: str) -> list[Color]:
    """Arm joints 1→7 dark→light blue-grey; hand joints in their finger's colour, base→tip dark→light."""
    if part == "arm":
        return [shade((70, 90, 200), k, schema.NUM_ARM_JOINTS) for k in range(schema.NUM_ARM_JOINTS)]
    per = schema.NUM_HAND_JOINTS // schema.NUM_FINGERS
    return [shade(FINGER_COLORS[f], k, per) for f in schema.FINGERS for k in range(per)]


def mic_colors(finger: str) -> list[Color]:
    return [shade(FINGER_COLORS[finger], k, schema.MICS_PER_FINGER) for k in range(schema.MICS_PER_FINGER)]


def joint_names(part: str) -> list[str]:
    return list(schema.JOINTS[JOINT_PARTS[part]])


# ── the 3D camera ────────────────────────────────────────────────────────────────────────────────────


@dataclass(frozen=True)
class Camera:
    """The 3D view's starting eye (world frame, metres)."""

    position: tuple[float, float, float]
    target: tuple[float, float, float]


def camera_on(points: np.ndarray, base: Sequence[float] = (0.0, 0.0, 0.0), distance_m: float = 0.55,
              height_m: float = 0.3, azimuth_deg: float = 50.0) -> Camera:
    """A camera looking at the centre of ``points`` (n, 3): the hand and the object over the episode.

    The eye stands ``distance_m`` away horizontally, on the side of the target away from the robot ``base``,
    turned ``azimuth_deg`` about the vertical (so the arm does not hide the hand), ``height_m`` above it.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    target = points.mean(0) if len(points) else np.zeros(3)
    away = target[:2] - np.asarray(base, dtype=np.float64)[:2]
    away = away / np.linalg.norm(away) if np.linalg.norm(away) > 1e-6 else np.array([1.0, 0.0])
    a = np.deg2rad(azimuth_deg)
    d = np.array([np.cos(a) * away[0] - np.sin(a) * away[1], np.sin(a) * away[0] + np.cos(a) * away[1]])
    eye = np.array([target[0] + distance_m * d[0], target[1] + distance_m * d[1], target[2] + height_m])
    return Camera(tuple(float(x) for x in eye), tuple(float(x) for x in target))


# ── the blueprint ────────────────────────────────────────────────────────────────────────────────────


def label_view_contents(quantity: str, finger: str, labels: bool, predictions: bool,
                        probabilities: bool | None = None) -> list[str]:
    """The entity paths of one finger's plot of ``quantity``: its label, estimate and probability."""
    probabilities = predictions if probabilities is None else probabilities
    contents = [label_path(quantity, finger)] if labels else []
    if predictions and quantity in PREDICTION_QUANTITIES:
        contents.append(prediction_path(quantity, finger))
        if probabilities and f"{quantity}_prob" in PROBABILITY_QUANTITIES:
            contents.append(prediction_path(f"{quantity}_prob", finger))
    return contents


#: the order of the tactile tabs (the first one shows when the recording opens)
TAB_ORDER = ("slip", "onset", "contact", "slip_magnitude", "normal_force")


def blueprint(
    predictions: bool = True,
    audio_window_s: float = 1.0,
    *,
    labels: bool = True,
    probabilities: bool | None = None,
    scene: bool = True,
    quantities: Sequence[str] = LABEL_QUANTITIES,
    camera: Camera | None = None,
    y_max: Mapping[str, float] | None = None,
):
    """The default layout, four columns.

    1. The 3D clone (camera on the hand and object); under it the episode text and the arm and hand joint
       plots (tabs: angles, velocities, targets).
    2. One audio plot per finger: its two microphones, the last ``audio_window_s`` before the time cursor.
    3. The 8 spectrograms: a row per finger, a column per microphone.
    4. One tab per tactile quantity with a plot per finger: label, estimate, probability.

    ``labels`` / ``predictions`` / ``probabilities`` (default: as ``predictions``) / ``scene`` say what was
    logged, so that no view is left without data. ``y_max`` fixes the top of a quantity's plots (the upper
    part stays free for the legend).
    """
    import rerun.blueprint as rrb

    probabilities = predictions if probabilities is None else probabilities
    cursor = rrb.TimeRangeBoundary.cursor_relative
    audio_range = rrb.VisibleTimeRange(TIME_TIMELINE, start=cursor(seconds=-audio_window_s), end=cursor(seconds=0.0))
    hidden = rrb.PlotLegend(visible=False)
    audio = rrb.Vertical(*[rrb.TimeSeriesView(origin=AUDIO, contents=[audio_path(f"{f}-{k}") for k in (1, 2)],
                                              name=f"{f} audio (mic 1 dark, 2 light)", time_ranges=[audio_range],
                                              plot_legend=hidden)
                           for f in schema.FINGERS], name="fingertip audio")
    spectro = rrb.Grid(*[rrb.Spatial2DView(origin=spectrogram_path(m), name=f"log-mel {m}")
                         for m in schema.MICROPHONES], grid_columns=schema.MICS_PER_FINGER,
                       name="log-mel spectrograms")

    y_max = dict(y_max or {})
    tabs = []
    for q in sorted(quantities, key=TAB_ORDER.index):
        views = []
        for f in schema.FINGERS:
            contents = label_view_contents(q, f, labels, predictions, probabilities)
            if not contents:
                continue
            top = BOUNDED_Y_MAX if q in ("contact", "onset", "slip") else y_max.get(q)
            axis = rrb.ScalarAxis(range=(-0.05 * (top or 1.0), top), zoom_lock=False) if top else None
            unit = f" [{UNITS[q]}]" if q in UNITS else ""
            views.append(rrb.TimeSeriesView(origin="/", contents=contents, name=f"{f} {QUANTITY_TITLES[q]}{unit}",
                                            axis_y=axis, plot_legend=rrb.PlotLegend(corner="RightTop")))
        if views:
            tabs.append(rrb.Vertical(*views, name=QUANTITY_TITLES[q]))

    joints = [rrb.Tabs(*[rrb.TimeSeriesView(origin=joint_path(s, part), name=f"{part} joint {JOINT_TITLES[s]}",
                                            plot_legend=hidden) for s in JOINT_TITLES], name=f"{part} joints")
              for part in JOINT_PARTS]
    info = rrb.TextDocumentView(origin=INFO, name="episode")
    lower_left = rrb.Horizontal(info, rrb.Vertical(*joints), column_shares=[1, 1])
    if scene:
        eye = None
        if camera is not None:
            eye = rrb.EyeControls3D(position=camera.position, look_target=camera.target, eye_up=(0.0, 0.0, 1.0))
        view3d = rrb.Spatial3DView(origin=SCENE, name="clone: contacts and slip arrows (magenta)", eye_controls=eye)
        left = rrb.Vertical(view3d, lower_left, row_shares=[9, 8])
    else:
        left = lower_left
    columns, shares = [left, audio, spectro], [5, 3, 3]
    if tabs:
        columns.append(rrb.Tabs(*tabs, name="tactile"))
        shares.append(3)
    return rrb.Blueprint(
        rrb.Horizontal(*columns, column_shares=shares),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=TIME_TIMELINE, state="expanded"),
    )


# ── the text panel ───────────────────────────────────────────────────────────────────────────────────


def info_markdown(
    *,
    title: str,
    facts: Sequence[tuple[str, str]],
    sample_rate: int,
    audio_window_s: float,
    audio_decimation: int,
    mel: Mapping[str, float],
    db_range: tuple[float, float] | None,
    arrow_scale_s: float,
) -> str:
    """The episode panel: what is shown, and every scale a plot or image does not carry itself."""
    mics = " · ".join(", ".join(m for m in schema.MICROPHONES if m.startswith(f)) for f in schema.FINGERS)
    lines = [f"### {title}", ""]
    lines += [f"- **{k}**: {v}" for k, v in facts]
    lines += [
        f"- **microphones**: {schema.NUM_MICROPHONES} channels at {sample_rate / 1000:g} kHz, "
        f"{schema.MICS_PER_FINGER} piezo microphones inside each fingertip ({mics})",
        "",
        "#### reading the views",
        f"- **tactile tabs**: one plot per finger. {LABEL_STYLE.name}: teal, thick, stepped; "
        f"{ESTIMATE_STYLE.name}: orange; {PROBABILITY_STYLE.name}: purple, thin",
        f"- **audio**: the last {audio_window_s:g} s before the time cursor; with decimation {audio_decimation} "
        f"each point pair is the min and max of {2 * audio_decimation} samples",
        f"- **log-mel**: {int(mel['n_mels'])} mel bands from {mel['f_min'] / 1000:g} kHz (bottom) to "
        f"{mel['f_max'] / 1000:g} kHz (top), n_fft {int(mel['n_fft'])}, hop {int(mel['hop'])} "
        f"({1000 * mel['hop'] / sample_rate:.1f} ms); the last {audio_window_s:g} s, newest on the right",
    ]
    if db_range is not None:
        lines.append(f"- **log-mel colours** (Inferno): black {db_range[0]:.0f} dB … yellow {db_range[1]:.0f} dB "
                     "(the episode's 1st–99.9th percentile)")
    lines.append(f"- **3D**: magenta dots are fingertip contacts; magenta arrows the fingertip's slip velocity "
                 f"relative to what it touches, 1 cm of arrow = {10.0 / arrow_scale_s:g} mm/s "
                 f"(arrow = velocity × {arrow_scale_s:g} s)")
    return "\n".join(lines)
