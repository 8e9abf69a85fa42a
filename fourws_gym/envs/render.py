"""Headless frame renderer for the curve-following environments.

:class:`CourseRenderer` draws one RGB frame per call with matplotlib's Agg canvas (no pyplot, so
it works without a display). The figure and all its artists are built once; each frame only
updates their data. Static parts (trace axes with their ticks, titles, the legend) are drawn
only when the trace limits change (1-2-5 steps with hysteresis, so rarely) and are otherwise
restored from a cached background ("blitting"); per frame only the map and the moving
artists are drawn, ~10-20 ms at 640x480.

Layout of a frame
-----------------
* left ~2/3: a top-down map that follows the car, centred 10 m ahead of it along its
  heading; at least 60 m x 45 m of ground at equal scale in x and y (about 60 m x 69 m at
  640x480), 10 m grid, x east / y north. It shows the reference path, the +-band tolerance
  edges (dashed, band shaded), the travelled trajectory, the car body and its four wheels
  (front dark, rear orange; true steering angles). A zoomed inset (10 m window, 1 m grid) in
  an upper corner shows the car at ~6x so that the wheel angles and the lateral offset are
  readable. Inset and legend sit on the left for a path that heads east overall (they then
  cover mostly ground behind the car), on the right otherwise.
* right ~1/3: live traces of the side-slip angle beta (deg) and of F_yx (N) over time, each
  with a zero line, and a text block with t, e_y, delta_f and delta_r.

Angles (psi, delta_f, delta_r, beta) are given in radians, ISO sign convention (positive =
counter-clockwise seen from above = to the left).
"""

from __future__ import annotations

import contextlib
import warnings
from collections import deque

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Polygon, Rectangle
from matplotlib.ticker import MaxNLocator
from matplotlib.transforms import Bbox, IdentityTransform

__all__ = ["CourseRenderer", "band_edges"]

_DPI = 100.0
_MAP_SPAN = (60.0, 45.0)  # minimum ground window of the map (m): width, height
_ZOOM_SPAN = 10.0  # minimum ground window of the zoomed inset (m)
_WHEEL_LEN = 0.6  # drawn wheel length (m)
_LOOK_AHEAD = 10.0  # the map is centred this far ahead of the car, along its heading (m)

# colours
_C_PATH = "#3a3a3a"
_C_BAND = "#8c8c8c"
_C_BAND_FILL = "#e9f2e4"
_C_TRAJ = "#d62728"
_C_BODY = "#9ecae1"
_C_BODY_EDGE = "#08519c"
_C_WHEEL_F = "#111111"
_C_WHEEL_R = "#e6550d"
_C_BETA = "#1f77b4"
_C_FYX = "#2ca02c"


def band_edges(path_xy: np.ndarray, band) -> tuple[np.ndarray, np.ndarray]:
    """Left and right edges of the tolerance band: ``path_xy`` offset by +-``band`` (one
    half-width, or one per path point) along the left-pointing unit normal of the polyline
    (ISO: left of the direction of travel)."""
    p = np.asarray(path_xy, dtype=float)
    band = np.asarray(band, dtype=float)
    if band.ndim == 1:
        band = band[:, None]
    if len(p) < 2:
        return p.copy(), p.copy()
    d = np.gradient(p, axis=0)
    norm = np.hypot(d[:, 0], d[:, 1])
    norm[norm == 0.0] = 1.0
    n = np.column_stack((-d[:, 1], d[:, 0])) / norm[:, None]
    return p + band * n, p - band * n


def _rot(theta: float) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


class CourseRenderer:
    """Renders the car following a reference path; see the module docstring for the layout.

    Parameters
    ----------
    path_xy : (n, 2) reference path in the ground frame (m).
    band : half-width of the tolerance band (m): one, or one per path point.
    track_f, track_r : full front / rear track widths (m).
    a, b : CG to front / rear axle (m).
    width, height : frame size in pixels.
    history : number of samples kept in the beta / F_yx traces.
    cones : (k, 2) ground positions of the course's cones (m), drawn as markers.
    """

    def __init__(
        self,
        path_xy: np.ndarray,
        band: float,
        track_f: float,
        track_r: float,
        a: float,
        b: float,
        width: int = 640,
        height: int = 480,
        history: int = 400,
        cones: np.ndarray | None = None,
    ):
        path = np.asarray(path_xy, dtype=float)
        if path.ndim != 2 or path.shape[1] != 2:
            raise ValueError(f"path_xy must have shape (n, 2), got {path.shape}")
        if int(width) < 16 or int(height) < 16:
            raise ValueError(f"frame size too small: {width}x{height}")
        self.path_xy = path
        self.band = np.asarray(band, dtype=float)
        if self.band.ndim == 1 and len(self.band) != len(path):
            raise ValueError(f"band must be one value or one per path point ({len(path)}), "
                             f"got {len(self.band)}")  # fmt: skip
        self.cones = np.zeros((0, 2)) if cones is None else np.asarray(cones, float).reshape(-1, 2)
        self.track_f, self.track_r = float(track_f), float(track_r)
        self.a, self.b = float(a), float(b)
        self.width, self.height = int(width), int(height)
        self.history = max(int(history), 2)
        self._left, self._right = band_edges(path, self.band)

        # car geometry in body axes (x forward, y left)
        half_l_front, half_l_rear = self.a + 0.5, self.b + 0.5
        half_w = 0.5 * (max(self.track_f, self.track_r) + 0.2)
        self._body = np.array(
            [
                [half_l_front, half_w],
                [-half_l_rear, half_w],
                [-half_l_rear, -half_w],
                [half_l_front, -half_w],
            ]
        )
        self._hubs = np.array(
            [
                [self.a, 0.5 * self.track_f],
                [self.a, -0.5 * self.track_f],
                [-self.b, 0.5 * self.track_r],
                [-self.b, -0.5 * self.track_r],
            ]
        )

        self._t: deque[float] = deque(maxlen=self.history)
        self._beta: deque[float] = deque(maxlen=self.history)
        self._fyx: deque[float] = deque(maxlen=self.history)
        self._pos = np.empty((256, 2))  # recorded car positions, grown by doubling
        self._n_pos = 0
        self._last_pose = (0.0, 0.0, 0.0)  # last finite (x, y, psi)

        self._fig: Figure | None = None
        self._plt_fig = None
        self._plt_img = None
        self._build()

    # ------------------------------------------------------------------ figure construction
    def _build(self) -> None:
        fig = Figure(figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI, facecolor="white")
        self._canvas = FigureCanvasAgg(fig)
        fs = float(np.clip(7.5 * min(self.width / 640, self.height / 480), 4.0, 12.0))

        # --- map (redrawn every frame: marked animated, so the cached background skips it)
        map_box = (0.01, 0.015, 0.635, 0.97)
        ax = fig.add_axes(map_box, animated=True)
        self._ax_map = ax
        self._map_art = self._add_scene(ax, lw_scale=1.0, grid_lw=0.6)
        # zoomed inset around the car (drawn as a child of the map); it and the legend go on
        # the side the path comes from (behind the car, which the look-ahead leaves mostly
        # free): left for a path heading east overall, else right
        behind_left = len(self.path_xy) < 2 or self.path_xy[-1, 0] >= self.path_xy[0, 0]
        zoom_box = (0.01 if behind_left else 0.64, 0.64, 0.35, 0.35)  # map-axes fractions
        self._zoom_art = self._add_scene(ax.inset_axes(zoom_box), lw_scale=1.6, grid_lw=0.5)
        # axes sizes in pixels, for equal-scale limits
        self._map_px = (map_box[2] * self.width, map_box[3] * self.height)
        self._zoom_px = (zoom_box[2] * self._map_px[0], zoom_box[3] * self._map_px[1])
        # legend: opaque, drawn once and then restored from its pixels after each map draw
        art = self._map_art
        self._legend = ax.legend(
            handles=[art["path"], art["left"], art["traj"], art["wf"], art["wr"]],
            labels=[
                "reference path",
                self._band_label(),
                "trajectory",
                "front wheels",
                "rear wheels",
            ],
            title="grid 10 m (zoom 1 m)",
            title_fontsize=fs * 0.8,
            loc="lower left" if behind_left else "lower right",
            fontsize=fs * 0.85,
            framealpha=1.0,
            fancybox=False,
            edgecolor="white",
            handlelength=1.6,
            borderpad=0.4,
            labelspacing=0.25,
        )
        self._legend.set_animated(True)
        # its frame, drawn each frame around the restored pixels (placed on the first frame)
        self._legend_frame = Rectangle(
            (0.0, 0.0),
            1.0,
            1.0,
            transform=IdentityTransform(),
            fill=False,
            edgecolor="#bbbbbb",
            lw=0.8,
            animated=True,
        )
        fig.add_artist(self._legend_frame)

        # --- traces
        x0, w = 0.745, 0.235
        axb = fig.add_axes((x0, 0.625, w, 0.315))
        axf = fig.add_axes((x0, 0.245, w, 0.315), sharex=axb)
        self._traces = []
        for axt, colour, name, floor, fmt in (
            (axb, _C_BETA, "\u03b2 [deg]", 0.5, "{:+.3f}"),
            (axf, _C_FYX, "F_yx [N]", 50.0, "{:+.1f}"),
        ):
            axt.axhline(0.0, color="#777777", lw=0.8, zorder=1)
            (ln,) = axt.plot([], [], color=colour, lw=1.4, zorder=2, animated=True)
            axt.set_title(name, fontsize=fs, loc="left", pad=3)
            val = axt.text(
                1.0,
                1.0,
                "",
                transform=axt.transAxes,
                fontsize=fs,
                ha="right",
                va="bottom",
                color=colour,
                animated=True,
            )
            axt.tick_params(labelsize=fs * 0.85, length=2, pad=1.5)
            axt.yaxis.set_major_locator(MaxNLocator(5))
            axt.xaxis.set_major_locator(MaxNLocator(4))
            axt.grid(True, color="#eeeeee", lw=0.5)
            for side in ("top", "right"):
                axt.spines[side].set_visible(False)
            axt.set_ylim(-floor, floor)
            self._traces.append(
                {"ax": axt, "line": ln, "value": val, "floor": floor, "fmt": fmt, "lim": floor}
            )
        axb.tick_params(labelbottom=False)
        axf.set_xlabel("t [s]", fontsize=fs * 0.9, labelpad=1)
        axb.set_xlim(0.0, 1.0)
        self._xlim: tuple[float, float] | None = None

        # --- status text: static labels (in the cached background) + animated values
        kw = {"fontsize": fs * 1.05, "family": "monospace", "va": "bottom", "color": "#222222"}
        fig.text(x0 - 0.03, 0.015, "t   =\ne_y =\n\u03b4_f =\n\u03b4_r =", ha="left", **kw)
        self._text = fig.text(x0 + 0.19, 0.015, "", ha="right", animated=True, **kw)
        self._fig = fig
        self._background = None  # cached pixels of the static parts
        self._legend_px = None  # cached pixels of the legend

    def _add_scene(self, ax, lw_scale: float, grid_lw: float) -> dict:
        """Path / band artists and (empty) moving artists of one map axes."""
        ax.set_facecolor("#fbfbfb")
        ax.set_xticks([])
        ax.set_yticks([])
        for sp in ax.spines.values():
            sp.set_color("#aaaaaa")
        ax.set_aspect("auto")  # the limits are set to the pixel aspect by hand (equal scale)
        art = {}
        art["grid"] = LineCollection(
            np.zeros((0, 2, 2)), colors="#e3e3e3", linewidths=grid_lw, zorder=0.5
        )
        ax.add_collection(art["grid"])
        left, right = self._left, self._right
        if len(self.path_xy) >= 2:
            ax.add_patch(
                Polygon(
                    np.vstack((left, right[::-1])),
                    closed=True,
                    facecolor=_C_BAND_FILL,
                    edgecolor="none",
                    zorder=1,
                )
            )
        (art["left"],) = ax.plot(
            left[:, 0], left[:, 1], "--", color=_C_BAND, lw=0.9 * lw_scale, zorder=2
        )
        ax.plot(right[:, 0], right[:, 1], "--", color=_C_BAND, lw=0.9 * lw_scale, zorder=2)
        if len(self.cones):
            ax.plot(self.cones[:, 0], self.cones[:, 1], "^", color="#f16913", ms=3.0 * lw_scale,
                    zorder=3.5)  # fmt: skip
        (art["path"],) = ax.plot(
            self.path_xy[:, 0], self.path_xy[:, 1], "-", color=_C_PATH, lw=1.1 * lw_scale, zorder=3
        )
        (art["traj"],) = ax.plot([], [], "-", color=_C_TRAJ, lw=1.3 * lw_scale, zorder=4)
        art["body"] = Polygon(
            self._body,
            closed=True,
            facecolor=_C_BODY,
            edgecolor=_C_BODY_EDGE,
            lw=0.8 * lw_scale,
            zorder=5,
        )
        ax.add_patch(art["body"])
        zero = np.zeros((2, 2, 2))
        for key, colour in (("wf", _C_WHEEL_F), ("wr", _C_WHEEL_R)):
            art[key] = LineCollection(
                zero, colors=colour, linewidths=2.2 * lw_scale, capstyle="butt", zorder=6
            )
            ax.add_collection(art[key])
        (art["cg"],) = ax.plot([], [], "o", color=_C_BODY_EDGE, ms=1.6 * lw_scale, zorder=7)
        art["ax"] = ax
        return art

    # ------------------------------------------------------------------ public API
    def reset(self) -> None:
        """Clear the beta / F_yx traces and the recorded trajectory."""
        self._t.clear()
        self._beta.clear()
        self._fyx.clear()
        self._n_pos = 0
        self._last_pose = (0.0, 0.0, 0.0)
        if self._fig is not None:  # re-fit the trace axes on the next frame
            self._xlim = None
            for tr in self._traces:
                tr["lim"] = tr["floor"]
                tr["ax"].set_ylim(-tr["floor"], tr["floor"])
            self._background = None

    def frame(
        self,
        x: float,
        y: float,
        psi: float,
        delta_f: float,
        delta_r: float,
        beta: float,
        F_yx: float,
        t: float,
        lateral_error: float,
        trajectory_xy: np.ndarray | None = None,
        history: np.ndarray | None = None,
    ) -> np.ndarray:
        """Render one frame; returns a ``(height, width, 3)`` uint8 RGB array.

        Angles in radians. Appends ``(t, beta, F_yx)`` to the traces, or, with ``history``
        ((m, 3) rows of t, beta, F_yx: every step since the episode began), shows those.
        Without ``trajectory_xy`` the trajectory drawn is the sequence of car positions
        passed to :meth:`frame` since the last :meth:`reset`.
        """
        if self._fig is None:  # rendering after close(): rebuild
            self._build()
        x, y, psi = float(x), float(y), float(psi)
        delta_f, delta_r = float(delta_f), float(delta_r)
        if np.isfinite((x, y, psi)).all():
            self._last_pose = (x, y, psi)
        else:  # a diverged state must not break rendering: keep the view where it was
            x, y, psi = self._last_pose
        if history is not None:
            h = np.asarray(history, dtype=float).reshape(-1, 3)[-self.history :]
            self._t.clear()
            self._beta.clear()
            self._fyx.clear()
            self._t.extend(h[:, 0])
            self._beta.extend(np.degrees(h[:, 1]))
            self._fyx.extend(h[:, 2])
        else:
            self._t.append(float(t))
            self._beta.append(float(np.degrees(beta)))
            self._fyx.append(float(F_yx))
        if self._n_pos == len(self._pos):
            self._pos = np.concatenate((self._pos, np.empty_like(self._pos)))
        self._pos[self._n_pos] = (x, y)
        self._n_pos += 1
        if trajectory_xy is None:
            traj = self._pos[: self._n_pos]
        else:
            traj = np.asarray(trajectory_xy, dtype=float).reshape(-1, 2)

        # map and zoom
        body, wheels = self._car_geometry(x, y, psi, delta_f, delta_r)
        ahead = _LOOK_AHEAD * np.array([np.cos(psi), np.sin(psi)])
        for art, (wpx, hpx), span, step, (cx, cy) in (
            (self._map_art, self._map_px, _MAP_SPAN, 10.0, (x + ahead[0], y + ahead[1])),
            (self._zoom_art, self._zoom_px, (_ZOOM_SPAN, _ZOOM_SPAN), 1.0, (x, y)),
        ):
            art["traj"].set_data(traj[:, 0], traj[:, 1])
            art["body"].set_xy(body)
            art["wf"].set_segments(wheels[:2])
            art["wr"].set_segments(wheels[2:])
            art["cg"].set_data([x], [y])
            scale = max(span[0] / wpx, span[1] / hpx)  # m per pixel, equal in x and y
            hw, hh = 0.5 * scale * wpx, 0.5 * scale * hpx
            art["ax"].set_xlim(cx - hw, cx + hw)
            art["ax"].set_ylim(cy - hh, cy + hh)
            art["grid"].set_segments(_grid(cx - hw, cx + hw, cy - hh, cy + hh, step))

        # traces and text
        t_arr = np.fromiter(self._t, float)
        dirty = self._update_xlim(t_arr)
        for tr, vals in zip(self._traces, (self._beta, self._fyx), strict=True):
            v = np.fromiter(vals, float)
            tr["line"].set_data(t_arr, v)
            tr["value"].set_text(tr["fmt"].format(v[-1]))
            dirty |= self._update_ylim(tr, v)
        self._text.set_text(
            f"{float(t):.2f} s\n{float(lateral_error):+.3f} m\n"
            f"{np.degrees(delta_f):+.2f}\u00b0\n{np.degrees(delta_r):+.2f}\u00b0"
        )

        # draw: cached static background, then the map, the legend and the moving artists
        fig, canvas = self._fig, self._canvas
        if self._legend_px is None:
            self._cache_legend()  # also caches the background
            dirty = False
        if dirty or self._background is None:
            canvas.draw()  # everything but the animated artists
            self._background = canvas.copy_from_bbox(fig.bbox)
        else:
            canvas.restore_region(self._background)
        fig.draw_artist(self._ax_map)
        canvas.restore_region(self._legend_px)
        fig.draw_artist(self._legend_frame)
        for tr in self._traces:
            fig.draw_artist(tr["line"])
            fig.draw_artist(tr["value"])
        fig.draw_artist(self._text)

        img = np.asarray(canvas.buffer_rgba())[..., :3]
        if img.shape[:2] != (self.height, self.width):  # float rounding of the figure size
            out = np.full((self.height, self.width, 3), 255, dtype=np.uint8)
            h, w = min(self.height, img.shape[0]), min(self.width, img.shape[1])
            out[:h, :w] = img[:h, :w]
            return out
        return np.array(img, dtype=np.uint8)  # a copy: the canvas buffer is reused

    @staticmethod
    def can_show() -> bool:
        """Whether :meth:`show` can open a window: an interactive matplotlib backend and,
        on Linux, a display."""
        import os
        import sys

        import matplotlib

        backend = matplotlib.get_backend().lower()
        if backend in ("agg", "pdf", "ps", "svg", "cairo", "template") or "inline" in backend:
            return False
        if sys.platform.startswith("linux"):
            return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        return True

    def _band_label(self) -> str:
        lo, hi = float(np.min(self.band)), float(np.max(self.band))
        if hi - lo < 1e-9:
            return f"\u00b1{hi:g} m band"
        return f"band \u00b1{lo:.2f}-{hi:.2f} m" + (", cones" if len(self.cones) else "")

    def show(self, frame: np.ndarray) -> None:
        """Show ``frame`` in a (reused) pyplot window; harmless on a non-interactive backend."""
        import matplotlib.pyplot as plt

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "non-interactive backend" notices
            if self._plt_fig is None or not plt.fignum_exists(self._plt_fig.number):
                plt.ion()
                self._plt_fig = plt.figure(
                    "fourws-gym", figsize=(self.width / _DPI, self.height / _DPI), dpi=_DPI
                )
                ax = self._plt_fig.add_axes((0.0, 0.0, 1.0, 1.0))
                ax.set_axis_off()
                self._plt_img = ax.imshow(frame, interpolation="nearest")
            else:
                self._plt_img.set_data(frame)
            self._plt_fig.canvas.draw_idle()
            plt.pause(1e-3)

    def close(self) -> None:
        """Release the figures; safe to call more than once."""
        if self._plt_fig is not None:
            with contextlib.suppress(Exception):  # closing a dead GUI window must not raise
                import matplotlib.pyplot as plt

                plt.close(self._plt_fig)
            self._plt_fig = None
            self._plt_img = None
        if self._fig is not None:
            self._fig.clear()
            self._fig = None
            self._canvas = None
            self._background = None
            self._legend_px = None

    # ------------------------------------------------------------------ helpers
    def _cache_legend(self) -> None:
        """Draw the legend once and keep the pixels strictly inside its opaque box (they do
        not depend on the map under it); its frame is drawn separately around them. Caches
        the static background on the way."""
        self._canvas.draw()
        self._background = self._canvas.copy_from_bbox(self._fig.bbox)
        self._fig.draw_artist(self._legend)
        bb = self._legend.get_window_extent()
        x0, y0 = np.ceil(bb.x0) + 1.0, np.ceil(bb.y0) + 1.0
        x1, y1 = np.floor(bb.x1) - 1.0, np.floor(bb.y1) - 1.0
        self._legend_px = self._canvas.copy_from_bbox(Bbox.from_extents(x0, y0, x1, y1))
        self._legend_frame.set_bounds(x0, y0, x1 - x0, y1 - y0)

    def _car_geometry(
        self, x: float, y: float, psi: float, delta_f: float, delta_r: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Body corners (4, 2) and wheel segments (4, 2, 2) in the ground frame; wheels are
        FL, FR, RL, RR."""
        R = _rot(psi)
        pos = np.array([x, y])
        body = self._body @ R.T + pos
        hubs = self._hubs @ R.T + pos
        ang = psi + np.array([delta_f, delta_f, delta_r, delta_r])
        u = 0.5 * _WHEEL_LEN * np.column_stack((np.cos(ang), np.sin(ang)))
        wheels = np.stack((hubs - u, hubs + u), axis=1)
        return body, wheels

    def _update_xlim(self, t: np.ndarray) -> bool:
        """Fit the shared time axis; True when the limits changed. The window width goes in
        1-2-5 steps and, once the history is full, jumps ahead by at least a third of it."""
        t0, t1 = float(t[0]), float(t[-1])
        if not (np.isfinite(t0) and np.isfinite(t1)):
            return False
        lim = self._xlim
        if lim is not None and lim[0] <= t0 and t1 <= lim[1]:
            return False
        lo = t0
        hi = lo + _nice_ceil(
            max(1.5 * (t1 - t0), 1.0) if len(t) == self.history else max(t1 - t0, 1.0)
        )
        self._xlim = (lo, hi)
        self._traces[0]["ax"].set_xlim(lo, hi)
        return True

    @staticmethod
    def _update_ylim(tr: dict, v: np.ndarray) -> bool:
        """Symmetric y-limits in 1-2-5 steps, grown when exceeded and shrunk only when the
        data use less than a quarter of them; True when they changed."""
        finite = v[np.isfinite(v)]
        m = float(np.max(np.abs(finite))) if finite.size else 0.0
        lim = tr["lim"]
        if m <= lim and (4.0 * m > lim or lim <= tr["floor"]):
            return False
        new = max(_nice_ceil(1.1 * m), tr["floor"])
        if new == lim:
            return False
        tr["lim"] = new
        tr["ax"].set_ylim(-new, new)
        return True


def _nice_ceil(v: float) -> float:
    """Smallest number of the form {1, 2, 5} x 10^k that is >= v (v > 0)."""
    if not np.isfinite(v) or v <= 0.0:
        return 1.0
    e = 10.0 ** np.floor(np.log10(v))
    for m in (1.0, 2.0, 5.0, 10.0):
        if m * e >= v * (1.0 - 1e-12):
            return float(m * e)
    return float(10.0 * e)


def _grid(x0: float, x1: float, y0: float, y1: float, step: float) -> np.ndarray:
    """Segments of a square grid of spacing ``step`` covering [x0, x1] x [y0, y1]."""
    xs = np.arange(np.ceil(x0 / step), np.floor(x1 / step) + 1.0) * step
    ys = np.arange(np.ceil(y0 / step), np.floor(y1 / step) + 1.0) * step
    vx = np.stack(
        (np.column_stack((xs, np.full_like(xs, y0))), np.column_stack((xs, np.full_like(xs, y1)))),
        axis=1,
    )
    hy = np.stack(
        (np.column_stack((np.full_like(ys, x0), ys)), np.column_stack((np.full_like(ys, x1), ys))),
        axis=1,
    )
    return np.concatenate((vx, hy))
