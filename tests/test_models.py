"""Models I, II, III against closed forms, each other, and physical invariants."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

import fourws_gym as F
from fourws_gym import kernel as K

U = 25.0


def bicycle_matrices(p, U):
    CF, CR, m, Iz, a, b = p.C_F, p.C_R, p.m, p.I_z, p.a, p.b
    A = np.array(
        [
            [-(CF + CR) / (m * U), -(a * CF - b * CR) / (m * U) - U],
            [-(a * CF - b * CR) / (Iz * U), -(a * a * CF + b * b * CR) / (Iz * U)],
        ]
    )
    B = np.array([CF / m, a * CF / Iz])
    return A, B


def test_model_I_matches_matrix_exponential_step_steer(ref):
    delta = 0.01
    res = F.simulate(ref, "I", speed=U, delta_f=delta, t_end=3.0, dt=0.005)
    A, B = bicycle_matrices(ref, U)
    Ainv = np.linalg.inv(A)
    for i in range(0, len(res.t), 50):
        exact = Ainv @ (expm(A * res.t[i]) - np.eye(2)) @ B * delta
        assert res.V[i] == pytest.approx(exact[0], abs=1e-8)  # RK4 error at dt = 5 ms
        assert res.r[i] == pytest.approx(exact[1], abs=1e-8)
    assert np.all(res.p == 0) and np.all(res.phi == 0)


@pytest.mark.parametrize("speed", [10.0, 25.0, 40.0])
def test_model_I_steady_yaw_rate_gain(car, speed):
    delta = 0.005
    res = F.simulate(car, "I", speed=speed, delta_f=delta, t_end=15.0, dt=0.01)
    gain = speed / (car.L + car.understeer_gradient * speed**2)
    assert res.r[-1] / delta == pytest.approx(gain, rel=1e-7)


@pytest.mark.parametrize("speed", [5.0, 13.0, 25.0, 35.0])
def test_eq9_zero_steady_sideslip(ref, speed):
    k = F.zero_sideslip_ratio(ref, speed)
    res = F.simulate(ref, "I", speed=speed, delta_f=0.01, delta_r=0.01 * k, t_end=15.0, dt=0.01)
    assert abs(res.beta[-1]) < 1e-9
    assert abs(res.r[-1]) > 1e-3  # the car does turn


def test_eq9_limits(ref):
    assert F.zero_sideslip_ratio(ref, 0.0) == pytest.approx(-ref.b / ref.a)
    u0 = math.sqrt(ref.b * ref.L * ref.C_R / (ref.a * ref.m))
    assert F.zero_sideslip_ratio(ref, u0) == pytest.approx(0.0, abs=1e-12)
    assert F.zero_sideslip_ratio(ref, 2 * u0) > 0


@pytest.mark.parametrize("model", ["II", "III"])
def test_linear_limit_reduces_to_model_I(car_linear, model):
    """Linear tyres, small steer: II and III agree with the bicycle in steady state; the
    transient differs only through the roll coupling (m_s h_ra dp/dt in eq 10/19).
    Every shipped vehicle."""
    delta = 1e-3
    kw = dict(speed=U, delta_f=delta, t_end=8.0, dt=0.005)
    r1 = F.simulate(car_linear, "I", **kw)
    rn = F.simulate(car_linear, model, **kw)
    # measured: 8e-7 (r), 2.3e-6 (V); the rest is atan vs its argument and the track terms
    assert rn.r[-1] == pytest.approx(r1.r[-1], rel=1e-5)
    assert rn.V[-1] == pytest.approx(r1.V[-1], rel=1e-5)
    assert rn.a_y[-1] == pytest.approx(r1.a_y[-1], rel=1e-5)
    # transient: within 0.2 % of the steady yaw rate at every instant (measured 0.10 %)
    assert np.max(np.abs(rn.r - r1.r)) < 2e-3 * abs(r1.r[-1])


def test_model_II_steady_roll_angle(car):
    res = F.simulate(car, "II", speed=U, delta_f=0.02, t_end=10.0, dt=0.005)
    hra = car.h_ra
    expected = car.m_s * hra * res.a_y[-1] / (car.K_roll - car.m_s * car.g * hra)
    assert res.phi[-1] == pytest.approx(expected, rel=1e-7)
    assert res.phi[-1] > 0  # a left turn rolls the body to phi > 0 (right side down)


def _error_at(ref, model, dt, t_end=2.0):
    steer = lambda t: 0.03 * np.sin(2.0 * t)  # noqa: E731
    fine = F.simulate(ref, model, speed=U, delta_f=steer, t_end=t_end, dt=dt / 16)
    res = F.simulate(ref, model, speed=U, delta_f=steer, t_end=t_end, dt=dt)
    return max(abs(res.V[-1] - fine.V[-1]), abs(res.r[-1] - fine.r[-1]))


@pytest.mark.parametrize("model", ["I", "II", "III"])
def test_rk4_observed_order(ref, model):
    e1, e2 = _error_at(ref, model, 0.04), _error_at(ref, model, 0.02)
    order = math.log2(e1 / e2)
    assert 3.6 < order < 4.4, (e1, e2, order)


@pytest.mark.parametrize("model", ["I", "II", "III"])
def test_mirror_symmetry_and_straight_running(ref, model):
    steer = lambda t: 0.03 * np.sin(1.5 * t) + 0.01  # noqa: E731
    kw = dict(speed=U, t_end=4.0, dt=0.005)
    a = F.simulate(ref, model, delta_f=steer, delta_r=lambda t: 0.2 * steer(t), **kw)
    b = F.simulate(ref, model, delta_f=lambda t: -steer(t), delta_r=lambda t: -0.2 * steer(t), **kw)
    for name in ("V", "p", "r", "phi", "Y", "psi", "beta", "a_y"):
        np.testing.assert_allclose(getattr(b, name), -getattr(a, name), rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.X, a.X, rtol=1e-13)
    np.testing.assert_allclose(b.F_yx, a.F_yx, rtol=1e-10, atol=1e-9)
    z = F.simulate(ref, model, delta_f=0.0, **kw)
    for name in ("V", "p", "r", "phi", "Y", "psi", "F_yx"):
        assert np.all(getattr(z, name) == 0.0), name
    np.testing.assert_allclose(z.X, U * z.t, rtol=1e-13)


def test_model_III_normal_loads(car):
    res = F.simulate(car, "III", speed=U, delta_f=0.03, t_end=3.0, dt=0.005)
    np.testing.assert_allclose(res.Fz.sum(axis=1), car.m * car.g, rtol=1e-12)
    assert np.all(res.a_y[1:] > 0)
    assert np.all(res.Fz[1:, 1] > res.Fz[1:, 0])  # front right (outer) > front left
    assert np.all(res.Fz[1:, 3] > res.Fz[1:, 2])  # rear right (outer) > rear left
    assert not res.lift_off.any()
    # front lateral transfer at the end equals eqs (31, 33, 35, 37)
    p, ay, phi = car, res.a_y[-1], res.phi[-1]
    wtf = (
        p.m_s * ay * p.h_ra * math.cos(phi) * (p.K_f / p.K_roll) / p.track_f
        + p.m_s * ay * (p.b / p.L) * p.h_f / p.track_f
        + p.m_uf * ay * p.h_uf / p.track_f
    )
    assert res.Fz[-1, 1] - p.fz_static_front == pytest.approx(wtf, rel=1e-9)


def test_model_III_lift_off_reported(ref):
    res = F.simulate(ref, "III", speed=30.0, delta_f=0.12, t_end=2.0, dt=0.005, mu=2.0)
    assert res.lift_off.any()
    assert np.all(res.Fz >= 0.0)
    assert np.all(res.Fz[res.lift_off].min(axis=1) == 0.0)


def _tight_reference(p, x, df, dr, U, mu=1.0):
    """Model III derivatives with the weight-transfer loop solved by root finding (pure numpy,
    independent of the kernel's Newton step)."""
    V, pr, r, phi = x[0], x[1], x[2], x[3]
    tf, tr = p.t_f, p.t_r
    al = np.array([
        df - math.atan((V + p.a * r) / (U - tf * r)),
        df - math.atan((V + p.a * r) / (U + tf * r)),
        dr + math.atan((p.b * r - V) / (U - tr * r)),
        dr + math.atan((p.b * r - V) / (U + tr * r)),
    ])  # fmt: skip
    delta = np.array([df, df, dr, dr])
    mh = p.m_s * p.h_ra
    mx = (p.m_s * p.g * p.h_ra - p.K_roll) * phi - p.D_roll * pr
    wf = (p.m_s * p.h_ra * math.cos(phi) * p.K_f / p.K_roll + p.m_s * p.b / p.L * p.h_f
          + p.m_uf * p.h_uf) / p.track_f  # fmt: skip
    wr = (p.m_s * p.h_ra * math.cos(phi) * p.K_r / p.K_roll + p.m_s * p.a / p.L * p.h_r
          + p.m_ur * p.h_ur) / p.track_r  # fmt: skip

    def solve(ay):
        fz = np.array([p.fz_static_front - wf * ay, p.fz_static_front + wf * ay,
                       p.fz_static_rear - wr * ay, p.fz_static_rear + wr * ay])  # fmt: skip
        fz = np.maximum(fz, 0.0)
        fy = np.array([p.tire_front.lateral_force(al[j], fz[j], mu) for j in (0, 1)]
                      + [p.tire_rear.lateral_force(al[j], fz[j], mu) for j in (2, 3)])  # fmt: skip
        sfy = np.sum(fy * np.cos(delta))
        M = np.array([[p.m, -mh], [-mh, p.I_xs]])
        ay_new, dp = np.linalg.solve(M, [sfy, mx])
        return ay_new, dp, fy

    ay = brentq(lambda a: solve(a)[0] - a, -15, 15, xtol=1e-14, rtol=1e-15)
    _, dp, fy = solve(ay)
    s, c = np.sin(delta), np.cos(delta)
    mz = (p.a * (fy[0] * c[0] + fy[1] * c[1]) - p.b * (fy[2] * c[2] + fy[3] * c[3])
          + tf * (fy[0] * s[0] - fy[1] * s[1]) + tr * (fy[2] * s[2] - fy[3] * s[3]))  # fmt: skip
    return ay - U * r, dp, mz / p.I_z


@pytest.mark.parametrize("n_newton,tol", [(1, 2e-4), (2, 1e-7), (3, 1e-11)])
def test_weight_transfer_loop_against_tight_reference(ref, n_newton, tol):
    """Curve-entry transient (steer ramp over 1.2 s to a_y ~ 6 m/s^2)."""
    steer = lambda t: 0.035 * np.clip(t / 1.2, 0, 1)  # noqa: E731
    res = F.simulate(ref, "III", speed=U, delta_f=steer, t_end=3.0, dt=0.005)
    P = K.pack_params(ref, n_newton=n_newton)
    W, out = np.zeros((5, K.N_STATE)), np.empty(K.N_OUT)
    worst = 0.0
    for i in range(0, len(res.t), 20):
        x = np.array([res.V[i], res.p[i], res.r[i], res.phi[i], 0, 0, 0.0])
        K.rhs_at(3, x, res.delta_f[i], 0.0, U, 1.0, P, W, out)
        dx = W[0]
        dV, dp, dr = _tight_reference(ref, x, res.delta_f[i], 0.0, U)
        worst = max(worst, abs(dx[0] - dV), abs(dx[1] - dp) * ref.h_ra, abs(dx[2] - dr) * ref.L)
    assert worst < tol


def test_traction_force_balances_eq18(ref):
    res = F.simulate(ref, "III", speed=U, delta_f=0.03, t_end=6.0, dt=0.005)
    # steady state: drive force + F_yx = -m V r (the x-part of the centripetal acceleration)
    assert res.F_traction[-1] + res.F_yx[-1] == pytest.approx(-ref.m * res.V[-1] * res.r[-1],
                                                             rel=1e-6)  # fmt: skip


def test_simulate_rejects_bad_input(ref):
    with pytest.raises(ValueError, match="model"):
        F.simulate(ref, "IV")
    with pytest.raises(ValueError, match="dt"):
        F.simulate(ref, dt=0.0)
    with pytest.raises(ValueError, match="dt"):
        F.simulate(ref, dt=-1e-3)
    with pytest.raises(ValueError, match="t_end"):
        F.simulate(ref, t_end=-1.0)
    with pytest.raises(ValueError, match="speed"):
        F.simulate(ref, speed=float("nan"))
    with pytest.raises(ValueError, match="mu"):
        F.simulate(ref, mu=0.0)
    with pytest.raises(ValueError, match="delta_f is not finite at t = 0.5"):
        F.simulate(ref, delta_f=lambda t: np.where(t >= 0.5, np.nan, 0.0), t_end=1.0, dt=0.01)
    with pytest.raises(ValueError, match="delta_r"):
        F.simulate(ref, delta_r=float("inf"))
    with pytest.raises(TypeError, match="delta_f"):
        F.simulate(ref, delta_f="left")
    with pytest.raises(TypeError, match="params"):
        F.simulate({"m": 1000})
    with pytest.raises(ValueError, match="x0"):
        F.simulate(ref, x0=[0, 0])


def test_scalar_only_callable_and_zero_duration(ref):
    res = F.simulate(ref, "III", delta_f=lambda t: math.sin(t) * 0.01, t_end=0.1, dt=0.01)
    assert len(res.t) == 11 and res.delta_f[5] == pytest.approx(math.sin(0.05) * 0.01)
    z = F.simulate(ref, "III", t_end=0.0)
    assert len(z.t) == 1 and z.V[0] == 0.0


def test_gain_steering_eqs_43_44(ref):
    theta = lambda t: 0.5 * np.sin(t)  # noqa: E731
    df, dr = F.gain_steering(theta, k1f=1 / 16, k2f=0.01, k1r=0.02, k2r=-0.005)
    t = 0.7
    assert df(t) == pytest.approx(0.5 * math.sin(t) / 16 + 0.01 * 0.5 * math.cos(t), rel=1e-8)
    assert dr(t) == pytest.approx(0.02 * 0.5 * math.sin(t) - 0.005 * 0.5 * math.cos(t), rel=1e-8)
    assert F.kinematic_front_steer(0.01, ref.L) == pytest.approx(math.atan(0.01 * ref.L))


def test_dataclasses_replace_revalidates(ref):
    car = dataclasses.replace(ref, I_z=2000.0)
    assert car.I_z == 2000.0 and car.L == ref.L
    with pytest.raises(ValueError, match="I_z"):
        dataclasses.replace(ref, I_z=-1.0)


@pytest.mark.parametrize("model", ["I", "II", "III"])
def test_derivatives_api_matches_simulation(ref, model):
    res = F.simulate(ref, model, speed=U, delta_f=0.02, t_end=12.0, dt=0.005)
    state = {"V": res.V[-1], "p": res.p[-1], "r": res.r[-1], "phi": res.phi[-1]}
    dx, out = F.derivatives(ref, state, delta_f=0.02, speed=U, model=model)
    for k in ("V", "p", "r", "phi"):
        assert abs(dx[k]) < 1e-9, k  # steady state
    assert dx["X"] == pytest.approx(U) and dx["psi"] == pytest.approx(res.r[-1])
    assert out["a_y"] == pytest.approx(res.a_y[-1], rel=1e-12)
    assert out["beta"] == pytest.approx(res.beta[-1], rel=1e-12)
    with pytest.raises(ValueError, match="unknown state field"):
        F.derivatives(ref, {"vy": 1.0}, 0.0)
    with pytest.raises(ValueError, match="delta_f"):
        F.derivatives(ref, {}, float("nan"))


def test_step_batch_equals_step_car_by_car(ref):
    """The batched kernel runs the same equations: each row equals a single-car step."""
    P = K.pack_params(ref)
    rng = np.random.default_rng(3)
    n = 9
    X = np.zeros((n, K.N_STATE))
    X[:, K.S_V], X[:, K.S_R] = rng.uniform(-1, 1, n), rng.uniform(-0.3, 0.3, n)
    DF, DR = rng.uniform(-0.05, 0.05, n), rng.uniform(-0.02, 0.02, n)
    Us, MU = rng.uniform(15, 35, n), rng.uniform(0.5, 1.0, n)
    OUT = np.empty((n, K.N_OUT))
    W = np.zeros((5, K.N_STATE))
    X0, X1, OUT1 = X.copy(), X.copy(), OUT.copy()
    K.step_batch(3, X, DF, DR, Us, MU, P, 0.005, 10, W, OUT)
    for i in range(n):
        K.step(3, X1[i], DF[i], DR[i], Us[i], MU[i], P, 0.005, 10, W, OUT1[i])
    np.testing.assert_array_equal(X, X1)
    np.testing.assert_array_equal(OUT, OUT1)
    assert np.all(X[:, K.S_X] > X0[:, K.S_X])  # the cars did move
