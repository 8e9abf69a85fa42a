"""Tests of the headless frame renderer (fourws_gym.envs.render)."""

import matplotlib

matplotlib.use("Agg")  # before anything imports pyplot

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from fourws_gym.envs.render import CourseRenderer, band_edges  # noqa: E402

BODY_RGB = (0x9E, 0xCA, 0xE1)  # car body fill colour


def _path(R=100.0):
    """30 m straight along +x, then a left quarter circle of radius R."""
    s = np.linspace(0.0, 30.0, 61)
    th = np.linspace(0.0, np.pi / 2, 200)[1:]
    return np.vstack(
        (
            np.column_stack((s, np.zeros_like(s))),
            np.column_stack((30.0 + R * np.sin(th), R - R * np.cos(th))),
        )
    )


def _renderer(**kw):
    return CourseRenderer(_path(), band=1.5, track_f=1.45, track_r=1.45, a=1.2, b=1.4, **kw)


def _frame(r, x=10.0, y=0.5, psi=0.0, t=0.0, **kw):
    args = {
        "delta_f": np.radians(2.0),
        "delta_r": np.radians(-1.0),
        "beta": 0.001,
        "F_yx": -50.0,
        "lateral_error": y,
    }
    args.update(kw)
    return r.frame(x, y, psi, t=t, **args)


@pytest.fixture
def renderer():
    r = _renderer()
    yield r
    r.close()


def test_frame_shape_and_dtype(renderer):
    img = _frame(renderer)
    assert img.shape == (480, 640, 3)
    assert img.dtype == np.uint8
    assert img.flags["C_CONTIGUOUS"]


@pytest.mark.parametrize("size", [(320, 240), (800, 450), (641, 479)])
def test_custom_size(size):
    w, h = size
    r = _renderer(width=w, height=h)
    try:
        img = _frame(r)
        assert img.shape == (h, w, 3)
        assert img.dtype == np.uint8
    finally:
        r.close()


def test_frame_not_uniform(renderer):
    img = _frame(renderer)
    assert img.std() > 10.0
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 50


def test_frames_differ_when_car_moves(renderer):
    a = _frame(renderer, x=10.0, t=0.0)
    b = _frame(renderer, x=25.0, y=1.0, t=0.1)
    assert a.shape == b.shape
    assert np.any(a != b)
    # the returned frame is a copy, not a view of the reused canvas buffer
    a2 = a.copy()
    _frame(renderer, x=40.0, t=0.2)
    np.testing.assert_array_equal(a, a2)


def test_frames_differ_with_psi_and_steering(renderer):
    a = _frame(renderer, psi=0.0)
    b = _frame(renderer, psi=0.3)
    assert np.count_nonzero(np.any(a != b, axis=2)) > 100
    c = _frame(renderer, psi=0.3, delta_f=np.radians(10.0))
    assert np.any(b != c)


def _body_pixels(renderer, img):
    """(row, col) of car-body pixels in the big map, outside the zoomed inset."""
    H, W = img.shape[:2]
    x0, y0, w, h = renderer._ax_map.get_position().bounds
    mask = np.all(img == np.array(BODY_RGB, dtype=np.uint8), axis=2)
    keep = np.zeros_like(mask)
    keep[int(H * (1 - y0 - h)) : int(H * (1 - y0)), int(W * x0) : int(W * (x0 + w))] = True
    zx, zy, zw, zh = renderer._zoom_art["ax"].get_position().bounds  # inset, after drawing
    keep[
        max(int(H * (1 - zy - zh)) - 3, 0) : int(H * (1 - zy)) + 3,
        max(int(W * zx) - 3, 0) : int(W * (zx + zw)) + 3,
    ] = False
    rows, cols = np.nonzero(mask & keep)
    centre = (H * (1 - y0 - h / 2), W * (x0 + w / 2))
    return rows, cols, centre


def test_car_drawn_where_it_is(renderer):
    # psi = 0: the car is drawn left of the map centre (the view looks ahead), level with it,
    # and its body is longer in x than in y
    img = _frame(renderer, x=10.0, y=0.5, psi=0.0)
    rows, cols, (rc, cc) = _body_pixels(renderer, img)
    assert rows.size > 20
    assert cols.mean() < cc - 20 and abs(rows.mean() - rc) < 10
    assert np.ptp(cols) > 1.5 * np.ptp(rows)
    # psi = 90 deg: below the centre, at its column, longer in y than in x
    img = _frame(renderer, x=130.0, y=100.0, psi=np.pi / 2, t=0.1)
    rows, cols, (rc, cc) = _body_pixels(renderer, img)
    assert rows.size > 20
    assert rows.mean() > rc + 20 and abs(cols.mean() - cc) < 10
    assert np.ptp(rows) > 1.5 * np.ptp(cols)


def test_reset_clears_traces(renderer):
    for k in range(12):
        _frame(renderer, x=10.0 + k, t=0.1 * k, beta=0.05 * k, F_yx=-700.0 * k)
    assert len(renderer._t) == 12
    renderer.reset()
    assert len(renderer._t) == len(renderer._beta) == len(renderer._fyx) == 0
    after_reset = _frame(renderer)
    assert len(renderer._t) == 1
    fresh = _renderer()
    try:
        # same picture as a fresh renderer: no old trace, trajectory or axis limits left
        np.testing.assert_array_equal(after_reset, _frame(fresh))
    finally:
        fresh.close()


def test_history_is_bounded():
    r = _renderer(history=10)
    try:
        for k in range(16):
            _frame(r, x=10.0 + 0.5 * k, t=0.05 * k)
        assert len(r._t) == 10
        assert r._t[0] == pytest.approx(0.05 * 6)
    finally:
        r.close()


def test_trajectory_argument(renderer):
    traj = np.column_stack((np.linspace(-10.0, 10.0, 50), np.full(50, 3.0)))
    a = _frame(renderer, trajectory_xy=traj)
    renderer.reset()
    b = _frame(renderer)
    assert np.any(a != b)


def test_close_is_idempotent():
    r = _renderer()
    img = _frame(r)
    r.close()
    r.close()
    # rendering after close rebuilds the figure instead of failing
    assert _frame(r, t=0.1).shape == img.shape
    r.close()
    r.close()


def test_show_headless(renderer):
    img = _frame(renderer)
    renderer.show(img)
    renderer.show(_frame(renderer, x=12.0, t=0.1))
    renderer.close()
    renderer.close()


def test_non_finite_inputs_do_not_crash(renderer):
    _frame(renderer)
    nan = float("nan")
    img = renderer.frame(nan, nan, nan, nan, nan, nan, nan, 0.1, nan)
    assert img.shape == (480, 640, 3)
    traj = np.array([[0.0, 0.0], [np.inf, 1.0]])
    assert _frame(renderer, t=0.2, trajectory_xy=traj).shape == (480, 640, 3)


def test_band_edges_offset_along_normal():
    path = np.column_stack((np.linspace(0.0, 10.0, 11), np.zeros(11)))
    left, right = band_edges(path, 1.5)
    np.testing.assert_allclose(left[:, 1], 1.5)  # ISO: left of +x is +y
    np.testing.assert_allclose(right[:, 1], -1.5)
    np.testing.assert_allclose(left[:, 0], path[:, 0])
    # circle: the edges are concentric circles of radius R -+ band (left turn)
    th = np.linspace(0.0, np.pi / 2, 500)
    circ = np.column_stack((50.0 * np.sin(th), 50.0 - 50.0 * np.cos(th)))
    left, right = band_edges(circ, 1.5)
    centre = np.array([0.0, 50.0])
    np.testing.assert_allclose(np.hypot(*(left - centre).T), 48.5, atol=1e-3)
    np.testing.assert_allclose(np.hypot(*(right - centre).T), 51.5, atol=1e-3)


def test_wheel_geometry_iso():
    r = _renderer()
    try:
        body, wheels = r._car_geometry(0.0, 0.0, 0.0, np.radians(10.0), np.radians(-5.0))
        centres = wheels.mean(axis=1)
        np.testing.assert_allclose(
            centres, [[1.2, 0.725], [1.2, -0.725], [-1.4, 0.725], [-1.4, -0.725]]
        )
        d = wheels[:, 1] - wheels[:, 0]
        np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), 0.6)
        np.testing.assert_allclose(np.degrees(np.arctan2(d[:, 1], d[:, 0])), [10, 10, -5, -5])
        # body: length a + b + 1, width max(track) + 0.2
        assert np.ptp(body[:, 0]) == pytest.approx(1.2 + 1.4 + 1.0)
        assert np.ptp(body[:, 1]) == pytest.approx(1.45 + 0.2)
        # rotated by psi = 90 deg: the front axle points north (+y)
        _, wheels = r._car_geometry(5.0, 5.0, np.pi / 2, 0.0, 0.0)
        np.testing.assert_allclose(wheels[:2].mean(axis=(0, 1)), [5.0, 6.2])
    finally:
        r.close()


def test_env_render_once_shows_every_step_so_far():
    """The traces come from every step, not only the steps at which render() was called."""
    import gymnasium as gym

    import fourws_gym  # noqa: F401

    env = gym.make("FourWS-Curve-v0", render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(30):
        env.step(np.zeros(2, np.float32))
    env.render()
    renderer = env.unwrapped._renderer
    assert len(renderer._t) == 31 and len(renderer._beta) == 31  # reset + 30 steps
    assert renderer._t[-1] == pytest.approx(30 * 0.05)


def test_human_render_without_a_display_warns(monkeypatch):
    import gymnasium as gym

    import fourws_gym  # noqa: F401

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    env = gym.make("FourWS-Curve-v0", render_mode="human")
    with pytest.warns(UserWarning, match="needs a display"):
        env.reset(seed=0)
    env.close()


def test_band_may_vary_along_the_path_and_cones_are_drawn():
    path = _path()
    band = np.linspace(0.2, 1.5, len(path))
    r = CourseRenderer(path, band=band, track_f=1.45, track_r=1.45, a=1.2, b=1.4,
                      cones=np.array([[10.0, 1.0], [10.0, -1.0]]))  # fmt: skip
    left, right = band_edges(path, band)
    assert np.hypot(*(left[0] - path[0])) == pytest.approx(0.2)
    assert np.hypot(*(left[-1] - path[-1])) == pytest.approx(1.5)
    frame = r.frame(10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    assert frame.shape == (480, 640, 3)
    with pytest.raises(ValueError, match="band must be one value or one per path point"):
        CourseRenderer(path, band=np.ones(3), track_f=1.45, track_r=1.45, a=1.2, b=1.4)
