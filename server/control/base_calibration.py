"""The math of calibrating two robot bases against each other: pure numpy, no plant.

Two steps, as on a real cell:
1. `fit_sphere_centre`: the tool arm touches a sphere of known radius several times; the ball
   centres of the stylus at the touches lie on a sphere of radius R_sphere + r_ball about the
   sphere's centre. Least squares (Gauss–Newton) gives the centre in the tool arm's base frame.
2. `fit_rigid_transform`: with the centres a_i (tool-arm base frame) of the sphere at several
   part-arm poses, and the same centres b_i known in the part arm's base frame (its forward
   kinematics), solve a = R b + p by SVD (Arun, Huang & Blostein 1987; Kabsch 1976) with the
   reflection guard: R = U diag(1, 1, det(U Vᵀ)) Vᵀ.

Degenerate input raises `DegenerateCalibrationError` with a message saying what is missing:
fewer than 3 points, points (nearly) on a line, touches whose directions do not pin a centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scenes.errors import DuetError
from scenes.rotations import rotation_angle

# Below this spread of the points about their best line [m] the rotation about that line is not
# determined by the data (it would be fitted to the noise).
MIN_SPREAD_M = 0.02


class CalibrationError(DuetError, ValueError):
    """A calibration cannot be computed from what was measured."""


class DegenerateCalibrationError(CalibrationError):
    """The measured points do not determine the unknowns (too few, collinear, …)."""


def _as_points(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        raise CalibrationError(f"{name}: expected an (n, 3) array of points, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{name}: points must be finite numbers")
    return a


def spread_off_line_m(points: np.ndarray) -> float:
    """RMS distance [m] of the points from their best-fitting line (0 for collinear points)."""
    c = points - points.mean(axis=0)
    s = np.linalg.svd(c, compute_uv=False)
    return float(np.sqrt(np.sum(s[1:] ** 2) / len(points)))


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


def _log_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis · angle) of R; adequate away from π (calibration errors are small)."""
    angle = rotation_angle(R)
    if angle < 1e-12:
        return _vee(R - R.T) / 2.0
    return angle / (2.0 * np.sin(angle)) * _vee(R - R.T)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) minimising Σ |a_i − (R b_i + p)|², R a proper rotation (det +1)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    H = (b - cb).T @ (a - ca)  # Σ b'_i a'_iᵀ
    U, _, Vt = np.linalg.svd(H)
    # reflection guard: the best orthogonal matrix may be a reflection (det −1) when the points
    # are nearly planar and noisy; flip the axis of the smallest singular value instead
    d = np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0
    R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R, ca - R @ cb


@dataclass(frozen=True)
class Uncertainty:
    """1σ of the estimate, from the residuals (first order) and by leave-one-out (jackknife).

    translation_std_m: of the part arm's base origin, in the tool-arm base frame (3,)
    rotation_std_rad:  of the rotation, as a small rotation vector in the tool-arm base frame (3,)
    The jackknife figures are NaN with fewer than 4 points (one left out leaves too few).
    """

    point_noise_m: float
    translation_std_m: np.ndarray
    rotation_std_rad: np.ndarray
    jackknife_translation_std_m: np.ndarray
    jackknife_rotation_std_rad: np.ndarray


@dataclass(frozen=True)
class RigidFit:
    """a ≈ R b + p: T_a_b, the b frame (part-arm base) in the a frame (tool-arm base)."""

    R: np.ndarray
    p: np.ndarray
    residuals_m: np.ndarray  # (n,) |a_i − (R b_i + p)|
    uncertainty: Uncertainty

    @property
    def T(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.p
        return T

    @property
    def residual_rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))


def check_correspondences(a, b, *, min_spread_m: float = MIN_SPREAD_M) -> tuple[np.ndarray, ...]:
    """Validated (a, b) point arrays, or DegenerateCalibrationError saying what is wrong."""
    a, b = (
        _as_points(a, "points in the tool-arm base frame"),
        _as_points(b, "points in the part-arm base frame"),
    )
    if len(a) != len(b):
        raise CalibrationError(f"{len(a)} tool-arm points but {len(b)} part-arm points")
    if len(a) < 3:
        raise DegenerateCalibrationError(
            f"{len(a)} common point(s): at least 3 points, not on one line, are needed"
        )
    for pts, frame in ((b, "part-arm"), (a, "tool-arm")):
        spread = spread_off_line_m(pts)
        if spread < min_spread_m:
            raise DegenerateCalibrationError(
                f"the {len(pts)} points are (nearly) collinear in the {frame} base frame: "
                f"{spread * 1000:.2f} mm off their common line, at least {min_spread_m * 1000:.0f} "
                "mm needed to fix the rotation about it"
            )
    return a, b


def _first_order_uncertainty(a, b, R, p, residuals) -> tuple[float, np.ndarray, np.ndarray]:
    """Per-coordinate noise σ from the residuals (3n − 6 degrees of freedom), propagated.

    Linearised about the estimate: a_i = R b_i + p + e_i, e_i ~ N(0, σ² I). With centred points
    b'_i = R(b_i − b̄), the rotation error δθ has covariance σ² (Σ [b'_i]×ᵀ [b'_i]×)⁻¹ and the
    centroid error σ²/n I; the base origin p sits at −R b̄ from the centroid, so it moves by
    δc + δθ × (p − ā).
    """
    n = len(a)
    sigma = float(np.sqrt(np.sum(residuals**2) / max(1, 3 * n - 6)))
    bc = (b - b.mean(axis=0)) @ R.T
    info = sum(_skew(v).T @ _skew(v) for v in bc)
    cov_rot = sigma**2 * np.linalg.inv(info)
    lever = _skew(p - a.mean(axis=0))  # δθ × lever = −[lever]× δθ
    cov_p = sigma**2 / n * np.eye(3) + lever @ cov_rot @ lever.T
    return sigma, np.sqrt(np.diag(cov_p)), np.sqrt(np.diag(cov_rot))


def _jackknife(a, b, R, p) -> tuple[np.ndarray, np.ndarray]:
    n = len(a)
    if n < 4:
        nan = np.full(3, np.nan)
        return nan, nan
    ps, rs = [], []
    for i in range(n):
        keep = np.arange(n) != i
        Ri, pi = kabsch(a[keep], b[keep])
        ps.append(pi)
        rs.append(_log_rotation(Ri @ R.T))
    ps, rs = np.array(ps), np.array(rs)
    k = (n - 1) / n
    return (
        np.sqrt(k * np.sum((ps - ps.mean(axis=0)) ** 2, axis=0)),
        np.sqrt(k * np.sum((rs - rs.mean(axis=0)) ** 2, axis=0)),
    )


def fit_rigid_transform(a, b, *, min_spread_m: float = MIN_SPREAD_M) -> RigidFit:
    """Least-squares T_a_b from ≥ 3 non-collinear corresponding points (rows of a and b)."""
    a, b = check_correspondences(a, b, min_spread_m=min_spread_m)
    R, p = kabsch(a, b)
    residuals = np.linalg.norm(a - (b @ R.T + p), axis=1)
    sigma, t_std, r_std = _first_order_uncertainty(a, b, R, p, residuals)
    jt, jr = _jackknife(a, b, R, p)
    return RigidFit(R, p, residuals, Uncertainty(sigma, t_std, r_std, jt, jr))


def pose_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error [m], rotation error [rad]) between two poses of the same frame."""
    dt = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]))
    return dt, rotation_angle(T_est[:3, :3] @ T_true[:3, :3].T)


# --- step 1: a sphere's centre from touches -------------------------------------------------


@dataclass(frozen=True)
class SphereFit:
    centre_m: np.ndarray  # (3,)
    residuals_m: np.ndarray  # (n,) |x_i − c| − radius
    condition: float  # smallest/largest eigenvalue of JᵀJ: 0 when the touches do not pin c

    @property
    def rms_m(self) -> float:
        return float(np.sqrt(np.mean(self.residuals_m**2)))


# The touch directions must spread over the sphere: with all of them in a narrow cone the centre
# slides sideways along the sphere almost freely.
MIN_SPHERE_CONDITION = 0.02


def fit_sphere_centre(
    points, radius_m: float, initial_m, *, iterations: int = 30, tol_m: float = 1e-10
) -> SphereFit:
    """Centre of a sphere of known radius through `points` (n ≥ 3), Gauss–Newton from
    `initial_m` (a sphere of known radius through 3 points has two mirror solutions: the
    initial guess, on the material side of the touches, picks the right one)."""
    x = _as_points(points, "touch points")
    if len(x) < 3:
        raise DegenerateCalibrationError(
            f"{len(x)} touch(es) on the sphere: at least 3 in different directions are needed"
        )
    c = np.asarray(initial_m, dtype=float).copy()
    for _ in range(iterations):
        d = x - c
        dist = np.linalg.norm(d, axis=1)
        if np.any(dist < 1e-9):
            raise CalibrationError("a touch point coincides with the sphere's centre estimate")
        r = dist - radius_m
        J = -d / dist[:, None]  # ∂r_i/∂c
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        c += step
        if np.linalg.norm(step) < tol_m:
            break
    d = x - c
    dist = np.linalg.norm(d, axis=1)
    J = d / dist[:, None]
    ev = np.linalg.eigvalsh(J.T @ J)
    cond = float(ev[0] / ev[-1])
    if cond < MIN_SPHERE_CONDITION:
        raise DegenerateCalibrationError(
            f"the touch directions are too close together to locate the sphere's centre "
            f"(conditioning {cond:.3f} < {MIN_SPHERE_CONDITION}); spread them further apart"
        )
    return SphereFit(c, dist - radius_m, cond)
