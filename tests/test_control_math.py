"""Control math: frame transforms, the pseudo-inverse and its null space, the objectives."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from scenes.arms import PART_ARM, TOOL_ARM
from scenes.rotations import rpy_to_matrix
from server.control.kinematics import DualArmModel
from server.control.objectives import ArmObjectives
from server.control.resolution import cholesky_solve, resolve, smallest_eigenvalue
from server.control.spatial import cross3, shift_jacobian, skew, wrench_to_frame

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
angles = arrays(np.float64, 3, elements=st.floats(-np.pi, np.pi))


@given(vec3, vec3)
def test_cross3_matches_numpy(a, b):
    assert np.allclose(cross3(a, b), np.cross(a, b))
    assert np.allclose(skew(a) @ b, np.cross(a, b))


@settings(deadline=None)  # the first example may compile the numba kernel
@given(arrays(np.float64, 6, elements=finite), angles, vec3, vec3)
def test_wrench_transform_preserves_power(w, rpy, p, v_point):
    """A wrench and a twist moved to another frame must give the same power (frame invariance)."""
    R = rpy_to_matrix(rpy)
    w_t = wrench_to_frame(w, R, p)
    # a rigid twist given at t's origin in t axes, seen at s's origin in s axes
    omega_t = v_point[::-1] * 0.1
    v_t = v_point
    v_s = R.T @ (v_t + np.cross(omega_t, p))
    omega_s = R.T @ omega_t
    power_s = w[:3] @ v_s + w[3:] @ omega_s
    power_t = w_t[:3] @ v_t + w_t[3:] @ omega_t
    assert power_s == pytest.approx(power_t, rel=1e-9, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (6, 12), elements=st.floats(-1, 1)),
    arrays(np.float64, 6, elements=finite),
    arrays(np.float64, 12, elements=finite),
    arrays(np.float64, 12, elements=st.floats(0.1, 10)),
)
def test_null_space_term_leaves_the_task_twist_unchanged(J, t, z, w):
    s = np.linalg.svd(J, compute_uv=False)
    if s[-1] < 0.2:  # keep away from singular draws: no damping in this test
        return
    res = resolve(J, t, 1.0 / w, z=z, damping_max=0.0, sigma_threshold=1e-6)
    assert res.damping == 0.0
    assert np.linalg.norm(J @ res.qd - t) <= 1e-9 * max(1.0, np.linalg.norm(t) + np.linalg.norm(z))
    # and the weighted minimum-norm solution is what remains without z
    res0 = resolve(J, t, 1.0 / w, damping_max=0.0, sigma_threshold=1e-6)
    assert np.linalg.norm(J @ res0.qd - t) <= 1e-9 * max(1.0, np.linalg.norm(t))


def test_damping_engages_only_near_singularity():
    J = np.eye(6)
    assert resolve(J, np.ones(6), None).damping == 0.0
    J[5, 5] = 1e-3
    r = resolve(J, np.ones(6), None, damping_max=0.05, sigma_threshold=0.05)
    assert r.damping > 0.0 and r.task_residual > 0.0
    assert np.all(np.isfinite(r.qd)) and np.abs(r.qd).max() < 1e3


def test_shift_jacobian_moves_the_reference_point(rng):
    J = rng.normal(size=(6, 12))
    r = rng.normal(size=3)
    qd = rng.normal(size=12)
    tw_a = J @ qd
    tw_b = shift_jacobian(J, r) @ qd
    assert np.allclose(tw_b[:3], tw_a[:3] + np.cross(tw_a[3:], r))
    assert np.allclose(tw_b[3:], tw_a[3:])


@pytest.mark.parametrize("arm", [TOOL_ARM, PART_ARM])
def test_manipulability_factorises_into_the_three_singularities(arm, rng):
    """|det J| = a2·L·|sin q5|·|sin(q3+β)|·r exactly, for spherical-wrist arms."""
    kin = DualArmModel()
    cols = kin.arms[arm.name].cols
    obj = ArmObjectives(arm)
    base = kin.layout.base(arm.name)
    for _ in range(50):
        q = rng.uniform(kin.lower, kin.upper)
        kin.update(q)
        J = kin.jacobian(f"{arm.name}/flange")[:, cols]
        wc = base.rotation.T @ (kin.position(f"{arm.name}/wrist_centre") - base.translation)
        c = obj.condition(float(q[cols][2]), float(q[cols][4]), wc[:2], 0.5)
        assert c.manipulability == pytest.approx(abs(np.linalg.det(J)), rel=1e-9)


@pytest.mark.parametrize("name", ["wrist", "elbow", "shoulder", "joint_limits"])
def test_descending_each_objective_gradient_improves_its_figure(name, rng):
    """A small step along −∇H must increase the figure the objective protects (|sin q5|, the
    elbow factor, the shoulder distance) or move the joints away from their limits."""
    kin = DualArmModel()
    arm = TOOL_ARM
    obj = ArmObjectives(arm)
    for _ in range(30):
        q = rng.uniform(kin.lower, kin.upper)
        kin.update(q)
        wc = kin.position("tool_arm/wrist_centre").copy()
        Jwc = kin.jacobian("tool_arm/wrist_centre")[:3, :6].copy()
        qa = q[:6]
        g = obj.gradients(qa, wc, Jwc)[name]
        if np.linalg.norm(g) < 1e-9:
            continue
        step = -1e-4 * g / np.linalg.norm(g)
        q2 = q.copy()
        q2[:6] += step
        kin.update(q2)
        wc2 = kin.position("tool_arm/wrist_centre")
        before = obj.condition(qa[2], qa[4], wc[:2], 0.0)
        after = obj.condition(q2[2], q2[4], wc2[:2], 0.0)
        if name == "wrist":
            assert after.wrist >= before.wrist - 1e-12
        elif name == "elbow":
            assert after.elbow >= before.elbow - 1e-12
        elif name == "shoulder":
            assert after.shoulder_m >= before.shoulder_m - 1e-12
        else:
            u0 = np.abs((qa - obj.mid) / obj.half)
            u1 = np.abs((q2[:6] - obj.mid) / obj.half)
            assert u1.max() <= u0.max() + 1e-12


# --- the compiled linear algebra of the resolution (numba) ----------------------------------


@settings(max_examples=80, deadline=None)
@given(arrays(np.float64, (6, 12), elements=st.floats(-1, 1)), st.floats(1e-12, 1.0))
def test_smallest_eigenvalue_matches_lapack(J, scale):
    """Jacobi on A = J Jᵀ (made near singular by shrinking one row) against LAPACK's dsyevd."""
    J = J.copy()
    J[5] *= scale
    A = J @ J.T
    want = np.linalg.eigvalsh(A)[0]
    assert smallest_eigenvalue(A) == pytest.approx(want, abs=1e-13 * max(1.0, np.abs(A).max()))


def test_cholesky_solve_solves_and_refuses_an_indefinite_matrix(rng):
    M = rng.normal(size=(6, 6))
    A = M @ M.T + 0.1 * np.eye(6)
    b = rng.normal(size=6)
    x = np.full(6, np.nan)
    assert cholesky_solve(A, b, x)
    np.testing.assert_allclose(A @ x, b, atol=1e-12)
    untouched = x.copy()
    assert not cholesky_solve(-A, b, x)  # not positive definite: refused, x as it was
    np.testing.assert_array_equal(x, untouched)


def test_an_exactly_singular_undamped_task_falls_back_to_least_squares():
    J = np.zeros((6, 12))
    J[:5, :5] = np.eye(5)  # the sixth direction cannot move at all
    t = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    r = resolve(J, t, None, damping_max=0.0, sigma_threshold=1e-9)
    np.testing.assert_allclose(r.qd[:5], t[:5], atol=1e-12)  # what can be done is done
    assert np.isfinite(r.qd).all() and r.damping == 0.0 and r.sigma_min == 0.0
