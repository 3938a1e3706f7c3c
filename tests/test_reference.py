"""The task-space references: a Lissajous curve started from rest (a time warp)."""
import numpy as np
import pytest

from drake_imp.sim.reference import lissajous, lissajous_reference, start_from_rest


def test_start_from_rest_is_a_smooth_time_warp():
    """tau' and tau'' are tau's derivatives (central differences), tau' rises from 0 to 1
    with zero slope at both ends, and tau = t - T/2 from T on."""
    T, h = 0.5, 1e-6
    for t in np.linspace(0.01, 0.8, 40):
        tau, dtau, ddtau = start_from_rest(t, T)
        assert dtau == pytest.approx((start_from_rest(t + h, T)[0] -
                                      start_from_rest(t - h, T)[0]) / (2 * h), abs=1e-6)
        assert ddtau == pytest.approx((start_from_rest(t + h, T)[1] -
                                       start_from_rest(t - h, T)[1]) / (2 * h), abs=1e-4)
    assert start_from_rest(0.0, T) == (0.0, 0.0, 0.0)
    assert start_from_rest(T, T) == (T / 2, 1.0, 0.0)
    assert start_from_rest(T - 1e-9, T)[2] == pytest.approx(0.0, abs=1e-6)


def test_a_circle_started_from_rest_starts_at_rest_and_joins_the_circle():
    from pydrake.systems.analysis import Simulator  # noqa: F401 - a context is enough
    A, w, phi, c, T = (np.array([0.05, 0.05]), np.array([1.5, 1.5]),
                       np.array([0.0, np.pi / 2]), np.array([0.3, 0.5]), 0.5)
    system = lissajous_reference(A, w, phi, c, start_from_rest=T)
    ctx = system.CreateDefaultContext()
    port = system.get_output_port()

    def at(t):
        ctx.SetTime(t)
        return port.Eval(ctx).reshape(3, 2)

    x0 = at(0.0)
    np.testing.assert_allclose(x0[0], lissajous(0.0, A, w, phi, c)[0], atol=1e-15)
    np.testing.assert_allclose(x0[1:], 0.0, atol=1e-15)          # at rest, no acceleration
    for t in (0.7, 2.0, 5.0):                                    # on the curve, T / 2 behind
        np.testing.assert_allclose(at(t), np.array(lissajous(t - T / 2, A, w, phi, c)),
                                   atol=1e-12)
    h = 1e-6                                                     # x_d', x_d'' consistent
    for t in (0.1, 0.3, 0.45):
        np.testing.assert_allclose(at(t)[1], (at(t + h)[0] - at(t - h)[0]) / (2 * h),
                                   atol=1e-7)
        np.testing.assert_allclose(at(t)[2], (at(t + h)[1] - at(t - h)[1]) / (2 * h),
                                   atol=1e-5)
