"""Property-based tests of the paper's quaternion algebra (attitude_estimator.core.quaternion)."""

from __future__ import annotations

import itertools
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from attitude_estimator.core import quaternion as Q

finite = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
quaternions = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 1e-3)
vectors = arrays(np.float64, 3, elements=finite)
unit_quaternions = quaternions.map(lambda q: q / np.linalg.norm(q))
small_vectors = arrays(np.float64, 3, elements=st.floats(-1.5, 1.5)).filter(
    lambda v: np.linalg.norm(v) < np.pi / 2
)


def same_rotation(p: np.ndarray, q: np.ndarray, atol: float = 1e-9) -> bool:
    return np.allclose(p, q, atol=atol) or np.allclose(p, -q, atol=atol)


# ---- ring and group laws -------------------------------------------------------------------


@given(quaternions, quaternions, quaternions)
def test_product_is_associative(p, q, r):
    left = Q.multiply(Q.multiply(p, q), r)
    right = Q.multiply(p, Q.multiply(q, r))
    assert np.allclose(left, right, rtol=1e-9, atol=1e-9 * np.abs(left).max())


@given(quaternions, quaternions, quaternions)
def test_product_distributes_over_addition(p, q, r):
    assert np.allclose(
        Q.multiply(p, Q.add(q, r)), Q.add(Q.multiply(p, q), Q.multiply(p, r)), atol=1e-9
    )


def test_product_is_not_commutative():
    i, j = np.array([0.0, 1, 0, 0]), np.array([0.0, 0, 1, 0])
    assert np.allclose(Q.multiply(i, j), [0, 0, 0, 1])  # i j = k
    assert np.allclose(Q.multiply(j, i), [0, 0, 0, -1])  # j i = −k
    assert np.allclose(Q.multiply(i, i), [-1, 0, 0, 0])  # i² = −1


@given(quaternions, quaternions)
def test_commutator_is_twice_the_cross_product(p, q):
    """p q − q p = (0, 2 p_v × q_v): non-commutative exactly when the vector parts differ."""
    diff = Q.multiply(p, q) - Q.multiply(q, p)
    assert np.allclose(diff[0], 0.0, atol=1e-9)
    assert np.allclose(diff[1:], 2 * np.cross(p[1:], q[1:]), atol=1e-9)


@given(quaternions)
def test_identity_and_inverse(q):
    assert np.allclose(Q.multiply(Q.IDENTITY, q), q)
    assert np.allclose(Q.multiply(q, Q.IDENTITY), q)
    assert np.allclose(Q.multiply(q, Q.inverse(q)), Q.IDENTITY, atol=1e-12)
    assert np.allclose(Q.multiply(Q.inverse(q), q), Q.IDENTITY, atol=1e-12)


@given(quaternions, quaternions)
def test_norm_is_multiplicative_and_conjugate_reverses(p, q):
    assert np.isclose(Q.norm(Q.multiply(p, q)), Q.norm(p) * Q.norm(q), rtol=1e-12)
    assert np.allclose(
        Q.conjugate(Q.multiply(p, q)), Q.multiply(Q.conjugate(q), Q.conjugate(p)), atol=1e-9
    )


# ---- rotation ------------------------------------------------------------------------------


@given(unit_quaternions, vectors)
def test_rotation_preserves_length(q, v):
    assert np.isclose(np.linalg.norm(Q.rotate(q, v)), np.linalg.norm(v), rtol=1e-12, atol=1e-12)


@given(unit_quaternions, unit_quaternions, vectors)
def test_rotations_compose(p, q, v):
    """Rotating by q, then by p, equals rotating by p ⊗ q."""
    assert np.allclose(Q.rotate(Q.multiply(p, q), v), Q.rotate(p, Q.rotate(q, v)), atol=1e-9)


@given(unit_quaternions, vectors)
def test_matrix_agrees_with_rotation_and_round_trips(q, v):
    assert np.allclose(Q.to_matrix(q) @ v, Q.rotate(q, v), atol=1e-9)
    assert same_rotation(Q.from_matrix(Q.to_matrix(q)), q)


def test_rotation_about_z_by_90_degrees():
    q = Q.from_axis_angle([0, 0, 1], np.pi / 2)
    assert np.allclose(Q.rotate(q, [1, 0, 0]), [0, 1, 0])
    assert np.allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])


@given(st.floats(-3.0, 3.0), st.floats(-1.5, 1.5), st.floats(-3.0, 3.0))
def test_euler_round_trip(roll, pitch, yaw):
    r, p, y = Q.to_euler(Q.from_euler(roll, pitch, yaw))
    assert np.allclose([r, p, y], [roll, pitch, yaw], atol=1e-9)


def test_euler_matches_axis_rotations():
    assert np.allclose(Q.from_euler(0.3, 0, 0), Q.from_axis_angle([1, 0, 0], 0.3))
    assert np.allclose(Q.from_euler(0, 0.3, 0), Q.from_axis_angle([0, 1, 0], 0.3))
    assert np.allclose(Q.from_euler(0, 0, 0.3), Q.from_axis_angle([0, 0, 1], 0.3))


# ---- exp / log / axis–angle ----------------------------------------------------------------


@given(small_vectors)
def test_exp_log_round_trip(v):
    q = Q.exp(v)
    assert np.isclose(Q.norm(q), 1.0, atol=1e-15)
    assert np.allclose(Q.log(q), v, atol=1e-12)


@given(unit_quaternions)
def test_log_exp_round_trip(q):
    assert np.allclose(Q.exp(Q.log(q)), q, atol=1e-12)


@given(vectors.filter(lambda v: np.linalg.norm(v) > 1e-6), st.floats(0.0, 3.1))
def test_axis_angle_round_trip(axis, angle):
    axis_out, angle_out = Q.to_axis_angle(Q.from_axis_angle(axis, angle))
    assert np.isclose(angle_out, angle, atol=1e-9)
    if angle > 1e-6:
        assert np.allclose(axis_out, axis / np.linalg.norm(axis), atol=1e-6)


@pytest.mark.parametrize("scale", [0.0, 1e-300, 1e-20, 1e-9, 1e-5, 1e-3])
def test_exp_and_log_are_exact_for_tiny_rotations(scale):
    v = np.array([1.0, -2.0, 0.5]) * scale
    q = Q.exp(v)
    assert np.all(np.isfinite(q))
    assert np.isclose(Q.norm(q), 1.0, atol=1e-15)
    assert np.allclose(Q.log(q), v, rtol=1e-12, atol=1e-300)


# ---- integrators ---------------------------------------------------------------------------


def test_exponential_integrator_is_exact_for_constant_rate():
    """10,000 steps of q ⊗ exp(½ωΔt) equal the closed form exp(½ω t) to 1e-12."""
    omega = np.array([0.3, -1.1, 2.0])  # rad/s
    dt, steps = 1e-3, 10_000
    q0 = Q.from_euler(0.2, -0.4, 1.0)
    qs = Q.integrate_exponential_batch(q0, np.tile(omega, (steps, 1)), np.full(steps, dt))
    closed_form = Q.multiply(q0, Q.exp(0.5 * omega * dt * steps))
    assert np.abs(qs[-1] - closed_form).max() < 1e-12
    k = 4321  # an intermediate step as well
    assert np.abs(qs[k - 1] - Q.multiply(q0, Q.exp(0.5 * omega * dt * k))).max() < 1e-12


def test_body_rates_multiply_on_the_right():
    """ROS convention: a body rate about the sensor x-axis, after yawing 90°, turns about
    world y."""
    q0 = Q.from_axis_angle([0, 0, 1], np.pi / 2)  # sensor x points along world y
    q1 = Q.integrate_exponential(q0, [1.0, 0, 0], 0.1)  # 0.1 rad about the sensor x-axis
    world_step = Q.multiply(q1, Q.conjugate(q0))  # rotation applied in the world frame
    axis, angle = Q.to_axis_angle(world_step)
    assert np.isclose(angle, 0.1)
    assert np.allclose(axis, [0, 1, 0])


def test_paper_convention_is_the_conjugate():
    """The paper's eq. 1.10, exp(½ωΔt) ⊗ q on the inertial→body quaternion, equals ours
    conjugated."""
    q = Q.from_euler(0.1, 0.2, 0.3)  # sensor → world
    omega, dt = np.array([0.5, -0.2, 0.9]), 0.01
    paper = Q.multiply(Q.exp(-0.5 * omega * dt), Q.conjugate(q))  # q_paper = q*
    assert np.allclose(Q.conjugate(paper), Q.integrate_exponential(q, omega, dt), atol=1e-15)


def _first_order_error(dt: float, duration: float = 1.0) -> float:
    omega = np.array([0.7, -0.5, 1.3])
    steps = round(duration / dt)
    qs = Q.integrate_first_order_batch(Q.IDENTITY, np.tile(omega, (steps, 1)), np.full(steps, dt))
    exact = Q.exp(0.5 * omega * duration)
    return float(np.linalg.norm(Q.to_rotation_vector(Q.multiply(Q.conjugate(exact), qs[-1]))))


def test_first_order_error_grows_with_dt_and_shows_its_order():
    """Global error of eq. 1.9 (normalised) over 1 s: grows with Δt, slope ≈ 2 in log–log
    (renormalising the first-order step makes it second-order for a constant rate)."""
    dts = [0.04, 0.02, 0.01, 0.005]
    errors = [_first_order_error(dt) for dt in dts]
    assert all(a > b for a, b in itertools.pairwise(errors))
    order = np.polyfit(np.log(dts), np.log(errors), 1)[0]
    assert 1.8 < order < 2.2, (errors, order)


def test_first_order_and_exponential_agree_for_small_steps():
    q = Q.from_euler(0.3, 0.1, -0.2)
    omega = np.array([0.1, 0.2, -0.3])
    a = Q.integrate_first_order(q, omega, 1e-6)
    b = Q.integrate_exponential(q, omega, 1e-6)
    assert np.allclose(a, b, atol=1e-13)


@given(unit_quaternions, vectors, st.floats(0.0, 0.1))
@settings(max_examples=50)
def test_integrators_return_unit_quaternions(q, omega, dt):
    for integrate in (Q.integrate_exponential, Q.integrate_first_order):
        out = integrate(q, omega, dt)
        assert np.isclose(np.linalg.norm(out), 1.0, atol=1e-14)


def test_zero_rate_leaves_orientation_unchanged():
    q = Q.from_euler(0.3, 0.1, -0.2)
    assert np.allclose(Q.integrate_exponential(q, [0, 0, 0], 0.01), q, atol=1e-15)
    assert np.allclose(Q.integrate_first_order(q, [0, 0, 0], 0.01), q, atol=1e-15)


# ---- bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("function", "args"),
    [
        (Q.normalise, ([0.0, 0, 0, 0],)),
        (Q.inverse, ([0.0, 0, 0, 0],)),
        (Q.normalise, ([1.0, 0, 0],)),
        (Q.multiply, ([1.0, 0, 0, 0], [1.0, 0, 0])),
        (Q.rotate, ([1.0, 0, 0, 0], [1.0, 0])),
        (Q.normalise, ([np.nan, 0, 0, 1],)),
        (Q.multiply, ([np.inf, 0, 0, 1], [1.0, 0, 0, 0])),
        (Q.exp, ([np.nan, 0, 0],)),
        (Q.integrate_exponential, ([1.0, 0, 0, 0], [0, 0, 1.0], -0.1)),
        (Q.integrate_exponential, ([1.0, 0, 0, 0], [0, 0, np.nan], 0.1)),
        (Q.from_axis_angle, ([0.0, 0, 0], 1.0)),
        (Q.from_matrix, (np.ones((3, 3)),)),
        (Q.from_matrix, (np.eye(4),)),
        (Q.integrate_exponential_batch, ([1.0, 0, 0, 0], np.zeros((3, 3)), np.zeros(2))),
        (Q.normalise, ("not a quaternion",)),
    ],
)
def test_bad_input_raises_value_error(function, args):
    with pytest.raises(ValueError):
        function(*args)


def test_batches_broadcast():
    qs = Q.from_euler(np.linspace(0, 1, 5), np.zeros(5), np.linspace(-1, 1, 5))
    assert qs.shape == (5, 4)
    assert Q.multiply(qs, Q.IDENTITY).shape == (5, 4)
    assert Q.to_matrix(qs).shape == (5, 3, 3)
    assert np.allclose(Q.from_matrix(Q.to_matrix(qs)), qs)


def test_imports_without_rclpy():
    code = "import sys; sys.modules['rclpy'] = None; import attitude_estimator.core.quaternion"
    subprocess.run([sys.executable, "-c", code], check=True)
