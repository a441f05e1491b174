"""The base calibration's fit from its touches, with what biases it estimated and the rest bounded.

From each planned touch the routine keeps (`TouchRecord`) the mean joint angles and contact force
of its two holds (at two forces) and the free-air F/T reading it was tared with. From these:

1. the tool's compliance: between the two holds the ball stays on the sphere while the force
   changes, so the arm moves by ΔF / K_c (rigid kinematics): c = 1/K_c = Δp·ΔF / |ΔF|², the
   median over the touches (the model's 10 % error, measured, biased the centres by 0.14 mm);
2. the payload's mass: the tare readings at the touches' different orientations are
   bias + m · (the weight's reading per kg): least squares for bias and m (a tool 120 g heavier
   than its catalogue sags the compliance 0.2 mm, the same at every touch: in the base pose);
3. each pose's sphere centre from the ball centres p_rigid(q) + (m g − F) c, then the rigid
   transform (Kabsch, `fit_rigid_transform`).

What the touches cannot estimate is propagated (`bound`): each source the fit does not estimate,
at its stated size (`UncertaintySpec`: the encoder zeros, the sphere's radius), and the estimated
ones at their standard errors, moved through the same fit by finite differences; the touches'
scatter by the rigid fit's first-order covariance. The 95 % bound is the 95 % quantile of the
translation's and the rotation's norm under that Gaussian.

The encoder zeros: the residuals' response to each joint's zero (at its stated size, the base
pose refitted) has singular values against the touches' noise; the directions at or above
`OBSERVABLE_SV` are estimated (truncated SVD: the joint zeros that best explain the residuals
within those directions, the fit redone with them), the others are not estimable from these
touches and never estimated. In the bound each direction keeps its stated size, or 1/s of it
where it was estimated. Measured on the default poses: none of the 12 directions reaches 10
(singular values 3.8, 2.4, 0.8, 0.2, ... on seed 0), so none is estimated: the poses move the
joints by ±10°, so a
joint zero acts almost as a turn of the whole base pose about that joint's axis, and each arm's
A1 exactly so (a zero error of the tool arm's A1 turns the part arm's base by it about the tool
arm's z axis: 1.9 m × 0.01° = 0.33 mm, which no touch can see).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.control.base_calibration import (
    RigidFit,
    _log_rotation,
    fit_rigid_transform,
    fit_sphere_centre,
)
from server.control.kinematics import DualArmModel
from server.control.wrench import GRAVITY_WORLD, ContactWrenchEstimator

# a direction whose effect on the residuals is this many times the touches' noise is estimated:
# measured over seeds 0-19 (encoder zeros only), estimating the directions at >= 3 (one or none
# of 12, singular values 3-4) did not pay: error median 0.584 against 0.566 mm, max 1.093 both,
# the bound (shrunk there) held in 16 of 20 against 17
OBSERVABLE_SV = 10.0
_BOUND_SAMPLES = 20000


@dataclass(frozen=True)
class Source:
    name: str
    sigma: float  # in the parameter's unit
    unit: str
    estimated: bool
    translation_mm: float  # 1σ effect on the base pose's translation (norm)
    rotation_deg: float  # 1σ effect on its rotation (norm)


@dataclass
class TouchFit:
    fit: RigidFit
    centres_tb_m: np.ndarray  # (n, 3) per pose
    centres_pb_m: np.ndarray  # (n, 3)
    sphere_rms_mm: list[float]
    compliance_n_mm: float  # estimated (or the model's)
    compliance_std_n_mm: float
    payload_kg: float  # estimated (or the compensated one)
    payload_std_kg: float
    sources: list[Source] = field(default_factory=list)
    cov_translation_m2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    cov_rotation_rad2: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    bound_translation_mm: float = math.nan
    bound_rotation_deg: float = math.nan
    encoder_singular_values: list[float] = field(default_factory=list)
    encoder_zeros_deg: list[float] = field(default_factory=lambda: [0.0] * 12)  # estimated
    # for a bound anywhere (`translation_bound_at`): each source's 1σ change of the base pose
    # [dp; dθ] and the touches' scatter (per-coordinate σ, points, their centroid, rotation cov)
    source_vectors: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))
    scatter: tuple[float, int, np.ndarray, np.ndarray] | None = None

    def translation_bound_at(self, x_tb_m: np.ndarray) -> float:
        """95 % bound [mm] of where a point fixed to the part arm's base lands, for the point
        at `x_tb_m` (tool-base frame): near the calibration's spheres the rotation's lever is
        short, at the part arm's base it is the base's own bound."""
        x = np.asarray(x_tb_m, dtype=float)
        cov = np.zeros((3, 3))
        for v in self.source_vectors:
            d = v[:3] + np.cross(v[3:], x - self.fit.p)
            cov += np.outer(d, d)
        if self.scatter is not None:
            sigma, n, centroid, cov_rot = self.scatter
            L = _skew(x - centroid)
            cov += sigma**2 / n * np.eye(3) + L @ cov_rot @ L.T
        return _bound(cov) * 1000.0

    def summary(self) -> dict[str, Any]:
        return {
            "bound_95": {
                "translation_mm": self.bound_translation_mm,
                "rotation_deg": self.bound_rotation_deg,
            },
            "estimated": {
                "compliance_n_mm": self.compliance_n_mm,
                "compliance_std_n_mm": self.compliance_std_n_mm,
                "payload_kg": self.payload_kg,
                "payload_std_kg": self.payload_std_kg,
            },
            "sources": [
                {
                    "name": s.name,
                    "sigma": s.sigma,
                    "unit": s.unit,
                    "estimated": s.estimated,
                    "translation_1sigma_mm": s.translation_mm,
                    "rotation_1sigma_deg": s.rotation_deg,
                }
                for s in self.sources
            ],
            "encoder_zeros": {
                "singular_values": self.encoder_singular_values,
                "observable_above": OBSERVABLE_SV,
                "estimated_directions": sum(
                    v >= OBSERVABLE_SV for v in self.encoder_singular_values
                ),
                "not_estimable": sum(v < OBSERVABLE_SV for v in self.encoder_singular_values),
                "estimate_deg": self.encoder_zeros_deg,
            },
        }


class _Model:
    """Ball centres and sphere centres from the records, for given model parameters."""

    def __init__(self, kin: DualArmModel, T_tb_w, T_pb_w, records, include_search=False):
        self.kin, self.T_tb_w, self.T_pb_w = kin, T_tb_w, T_pb_w
        self.records = [r for r in records if (include_search or not r.search)]
        self.poses = sorted({r.pose_index for r in self.records})

    def _tool_point(self, q: np.ndarray) -> np.ndarray:
        self.kin.update(q)
        return (self.T_tb_w @ np.append(self.kin.position("tool_arm/tool_point"), 1.0))[:3]

    def _sphere(self, q: np.ndarray) -> np.ndarray:
        T = self.T_pb_w @ self.kin.forward(q, "workpiece")
        return T[:3, 3].copy()

    def solve(
        self, dq: np.ndarray, c_m_n: float, mass_kg: float, rho: float
    ) -> tuple[RigidFit, np.ndarray, np.ndarray, list[float]]:
        R_tb_w = self.T_tb_w[:3, :3]
        a, b, rms = [], [], []
        for k in self.poses:
            recs = [r for r in self.records if r.pose_index == k]
            pts = []
            for r in recs:
                centres = [
                    self._tool_point(q + dq) + R_tb_w @ ((mass_kg * GRAVITY_WORLD - f) * c_m_n)
                    for q, f in zip(r.q_rad, r.force_world_n, strict=True)
                ]
                pts.append(np.mean(centres, axis=0))
            pts = np.array(pts)
            guess = pts.mean(axis=0) + rho * _mean_direction(recs, self)
            sf = fit_sphere_centre(pts, rho, guess)
            a.append(sf.centre_m)
            rms.append(sf.rms_m * 1000.0)
            q_pose = np.mean([r.q_rad[0] for r in recs], axis=0)
            b.append(self._sphere(q_pose + dq))
        a, b = np.array(a), np.array(b)
        return fit_rigid_transform(a, b), a, b, rms


def _mean_direction(recs, model: _Model) -> np.ndarray:
    """The mean stylus direction of the touches (tool-base frame): the centre lies beyond."""
    ds = []
    for r in recs:
        model.kin.update(r.q_rad[0])
        T = model.T_tb_w @ model.kin.forward(r.q_rad[0], "tool_arm/tool_point")
        ds.append(T[:3, 2])
    d = np.mean(ds, axis=0)
    return d / np.linalg.norm(d)


def estimate_compliance(model: _Model, c_model: float) -> tuple[float, float]:
    """(1/K_c [m/N], its standard error) from the touches with two holds; the model's figure
    with a zero error when there are none."""
    cs = []
    for r in model.records:
        if len(r.q_rad) < 2:
            continue
        dp = model._tool_point(r.q_rad[1]) - model._tool_point(r.q_rad[0])
        df = model.T_tb_w[:3, :3] @ (r.force_world_n[1] - r.force_world_n[0])
        if float(df @ df) < 1.0:  # less than 1 N between the holds
            continue
        cs.append(float(dp @ df) / float(df @ df))
    if len(cs) < 3:
        return c_model, 0.0
    cs = np.array(cs)
    med = float(np.median(cs))
    mad = float(np.median(np.abs(cs - med))) * 1.4826
    return med, 1.2533 * mad / math.sqrt(len(cs))


def estimate_payload(records, com_m: np.ndarray, m_model: float) -> tuple[float, float]:
    """(mass [kg], standard error) from the tare readings: raw force = bias + m · G(R)."""
    est = ContactWrenchEstimator(1.0, com_m)
    rows, rhs = [], []
    for r in records:
        G = est.gravity_reading(r.tare_R_world_sensor)[:3]
        for i in range(3):
            row = np.zeros(4)
            row[i] = 1.0
            row[3] = G[i]
            rows.append(row)
            rhs.append(r.tare_raw[i])
    if len(records) < 4:
        return m_model, 0.0
    A, y = np.array(rows), np.array(rhs)
    x, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ x
    dof = max(1, len(y) - 4)
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(A.T @ A)
    return float(x[3]), float(math.sqrt(cov[3, 3]))


def _pose_delta(f0: RigidFit, f1: RigidFit) -> tuple[np.ndarray, np.ndarray]:
    return f1.p - f0.p, _log_rotation(f1.R @ f0.R.T)


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _scatter(fit: RigidFit, a: np.ndarray, b: np.ndarray, scale: float = 1.0):
    """(σ, n, centroid, rotation covariance) of the rigid fit's first-order scatter."""
    sigma = fit.uncertainty.point_noise_m * scale
    bc = (b - b.mean(axis=0)) @ fit.R.T
    info = sum(_skew(v).T @ _skew(v) for v in bc)
    return sigma, len(a), a.mean(axis=0), sigma**2 * np.linalg.inv(info)


def _bound(cov: np.ndarray) -> float:
    rng = np.random.default_rng(0)
    L = np.linalg.cholesky(cov + 1e-30 * np.eye(3))
    x = rng.standard_normal((_BOUND_SAMPLES, 3)) @ L.T
    return float(np.quantile(np.linalg.norm(x, axis=1), 0.95))


def fit_touches(
    kin: DualArmModel,
    T_tb_w: np.ndarray,
    T_pb_w: np.ndarray,
    records,
    *,
    rho: float,
    compliance_n_m: float,
    payload: tuple[float, np.ndarray],
    encoder_zero_rad: float,
    radius_tol_m: float,
) -> TouchFit:
    """The fit described in the module docstring."""
    model = _Model(kin, T_tb_w, T_pb_w, records)
    c0 = 1.0 / compliance_n_m
    c, c_std = estimate_compliance(model, c0)
    m, m_std = estimate_payload(records, payload[1], payload[0])
    dq0 = np.zeros(12)
    fit, a, b, rms = model.solve(dq0, c, m, rho)
    srcs: list[tuple[str, float, str, bool, np.ndarray, np.ndarray]] = []

    def effect(name, sigma, unit, estimated, dc=0.0, dm=0.0, drho=0.0):
        """A source's 1σ change of the base pose, about the final fit (the joint zeros as
        estimated)."""
        if sigma == 0.0:
            srcs.append((name, sigma, unit, estimated, np.zeros(3), np.zeros(3)))
            return
        f1, *_ = model.solve(dq_est, c + dc, m + dm, rho + drho)
        dt, dr = _pose_delta(fit, f1)
        srcs.append((name, sigma, unit, estimated, dt, dr))

    names = [f"tool_arm A{i + 1}" for i in range(6)] + [f"part_arm A{i + 1}" for i in range(6)]
    sv: list[float] = []
    dq_est = dq0.copy()
    shrink = np.ones(12)  # per right-singular direction: the share of σ left after the fit
    V = np.eye(12)
    G = np.zeros((6, 12))  # the base pose's response to each joint zero at its stated size
    if encoder_zero_rad > 0:
        # the residuals' response to each joint's zero (the base pose refitted each time)
        resid0 = (a - (b @ fit.R.T + fit.p)).ravel()
        cols = []
        for j in range(12):
            dq = dq0.copy()
            dq[j] = encoder_zero_rad
            f1, a1, b1, _ = model.solve(dq, c, m, rho)
            cols.append((a1 - (b1 @ f1.R.T + f1.p)).ravel() - resid0)
        noise = max(fit.uncertainty.point_noise_m, 2e-6)
        U, S, Vt = np.linalg.svd(np.array(cols).T / noise, full_matrices=True)
        S = np.concatenate([S, np.zeros(12 - len(S))])  # fewer residuals than joints: zeros
        sv = [float(x) for x in S]
        V = Vt.T
        # estimate the observable directions only (truncated SVD, in units of the stated size)
        x = np.zeros(12)
        for k_, s_ in enumerate(S):
            if s_ >= OBSERVABLE_SV:
                x[k_] = float(U[:, k_] @ (-resid0 / noise)) / s_
                shrink[k_] = 1.0 / s_
        if np.any(x):
            dq_est = encoder_zero_rad * (V @ x)
            fit, a, b, rms = model.solve(dq_est, c, m, rho)
        for j in range(12):
            dq = dq_est.copy()
            dq[j] += encoder_zero_rad
            f1, *_ = model.solve(dq, c, m, rho)
            dt, dr = _pose_delta(fit, f1)
            G[:, j] = np.concatenate([dt, dr])
    # the joint zeros' share: along each singular direction, what the fit left of its size
    Gd = G @ V * shrink  # (6, 12): the base pose's response per direction, at its σ left
    for k_ in range(12 if encoder_zero_rad > 0 else 0):
        est = bool(shrink[k_] < 1.0)
        dt, dr = Gd[:3, k_], Gd[3:, k_]
        main = int(np.argmax(np.abs(V[:, k_])))
        srcs.append((f"encoder zeros, direction {k_ + 1} (mostly {names[main]})",
                     math.degrees(encoder_zero_rad) * shrink[k_], "deg", est, dt, dr))  # fmt: skip
    effect("sphere radius", radius_tol_m / math.sqrt(3.0) * 1000.0, "mm", False,
           drho=radius_tol_m / math.sqrt(3.0))  # fmt: skip
    effect("compliance (estimated)", c_std * 1000.0, "mm/N", True, dc=c_std)
    effect("payload mass (estimated)", m_std, "kg", True, dm=m_std)
    u = fit.uncertainty
    cov_t = np.diag(u.translation_std_m**2)
    cov_r = np.diag(u.rotation_std_rad**2)
    sources = [
        Source("touch scatter (fit)", u.point_noise_m * 1000.0, "mm", True,
               float(np.linalg.norm(u.translation_std_m)) * 1000.0,
               math.degrees(float(np.linalg.norm(u.rotation_std_rad)))),
    ]  # fmt: skip
    for name, sigma, unit, est, dt, dr in srcs:
        cov_t += np.outer(dt, dt)
        cov_r += np.outer(dr, dr)
        sources.append(Source(name, sigma, unit, est, float(np.linalg.norm(dt)) * 1000.0,
                              math.degrees(float(np.linalg.norm(dr)))))  # fmt: skip
    out = TouchFit(
        fit, a, b, rms, 1.0 / c / 1000.0, c_std / c**2 / 1000.0, m, m_std, sources, cov_t, cov_r
    )
    out.bound_translation_mm = _bound(cov_t) * 1000.0
    out.bound_rotation_deg = math.degrees(_bound(cov_r))
    out.source_vectors = np.array([np.concatenate([x[4], x[5]]) for x in srcs]).reshape(-1, 6)
    out.scatter = _scatter(fit, a, b)
    out.encoder_singular_values = sv
    out.encoder_zeros_deg = np.rad2deg(dq_est).tolist()
    return out


# --- the manual path: marks jogged to by each arm's tip ---------------------------------------


def read_points_file(path) -> np.ndarray:
    """(n, 12) joint angles [deg] from a CSV (one mark per row: tool_arm A1..A6, part_arm
    A1..A6; a header row and `#` comments allowed) or a TOML file (`[[point]]` tables with
    `tool_arm_deg` and `part_arm_deg`). Raises ValueError naming the file and row."""
    from pathlib import Path

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    rows: list[list[float]] = []
    if path.suffix.lower() == ".toml":
        import tomllib

        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML ({e})") from None
        for i, pt in enumerate(data.get("point", [])):
            try:
                t, p = list(map(float, pt["tool_arm_deg"])), list(map(float, pt["part_arm_deg"]))
            except (KeyError, TypeError, ValueError):
                raise ValueError(
                    f"{path}: point {i + 1} needs tool_arm_deg and part_arm_deg (6 numbers each)"
                ) from None
            if len(t) != 6 or len(p) != 6:
                raise ValueError(f"{path}: point {i + 1}: 6 joint angles per arm")
            rows.append(t + p)
    else:
        for n, line in enumerate(text.splitlines(), start=1):
            line = line.split("#", 1)[0].strip()
            if not line:
                continue
            cells = [c.strip() for c in line.split(",")]
            try:
                vals = [float(c) for c in cells]
            except ValueError:
                if not rows:
                    continue  # a header
                raise ValueError(f"{path}: line {n}: not 12 numbers") from None
            if len(vals) != 12:
                raise ValueError(
                    f"{path}: line {n}: {len(vals)} values, 12 expected (tool_arm A1..A6, "
                    "part_arm A1..A6 [deg])"
                )
            rows.append(vals)
    out = np.array(rows, dtype=float).reshape(-1, 12)
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{path}: joint angles must be finite numbers")
    return out


def fit_points(
    kin: DualArmModel,
    T_tb_w: np.ndarray,
    T_pb_w: np.ndarray,
    q_deg: np.ndarray,
    *,
    tip_tolerance_m: float,
    encoder_zero_rad: float,
) -> TouchFit:
    """The base pose from marks jogged to by both arms' tips (rows: the 12 joint angles [deg]):
    the tool arm's tool point and the part arm's workpiece point in their base frames, Kabsch,
    the same bound (the tips' placing scatter from the residuals, at least a third of the
    tolerance, and the encoder zeros propagated). Fewer than 3 marks, collinear marks
    (DegenerateCalibrationError) or a residual beyond the tolerance (CalibrationError) are
    refused with the reason."""
    from server.control.base_calibration import CalibrationError, check_correspondences

    q_all = np.deg2rad(np.asarray(q_deg, dtype=float).reshape(-1, 12))
    A = kin.arms["tool_arm"].cols
    B = kin.arms["part_arm"].cols

    def points(dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = [], []
        for q in q_all:
            q12 = np.zeros(12)
            q12[A], q12[B] = q[:6], q[6:]
            q12 = q12 + dq
            kin.update(q12)
            a.append((T_tb_w @ np.append(kin.position("tool_arm/tool_point"), 1.0))[:3])
            b.append((T_pb_w @ kin.forward(q12, "workpiece"))[:3, 3])
        return np.array(a), np.array(b)

    a, b = points(np.zeros(12))
    check_correspondences(a, b)
    fit = fit_rigid_transform(a, b)
    worst = float(fit.residuals_m.max())
    if worst > tip_tolerance_m:
        k = int(np.argmax(fit.residuals_m))
        raise CalibrationError(
            f"mark {k + 1} is {worst * 1000:.2f} mm off the fit (the tips' tolerance "
            f"{tip_tolerance_m * 1000:.2f} mm): jog both tips to that mark again"
        )
    u = fit.uncertainty
    # the residuals see the placing scatter, but with few marks they may be lucky: at least a
    # third of the tolerance per coordinate
    scale = max(1.0, (tip_tolerance_m / 3.0) / max(u.point_noise_m, 1e-12))
    cov_t = np.diag((u.translation_std_m * scale) ** 2)
    cov_r = np.diag((u.rotation_std_rad * scale) ** 2)
    sources = [
        Source("tip placing (fit)", u.point_noise_m * scale * 1000.0, "mm", True,
               float(np.linalg.norm(u.translation_std_m * scale)) * 1000.0,
               math.degrees(float(np.linalg.norm(u.rotation_std_rad * scale)))),
    ]  # fmt: skip
    names = [f"tool_arm A{i + 1}" for i in range(6)] + [f"part_arm A{i + 1}" for i in range(6)]
    vectors = []
    for j in range(12):
        if encoder_zero_rad <= 0:
            break
        dq = np.zeros(12)
        idx = (list(range(A.start, A.stop)) + list(range(B.start, B.stop)))[j]
        dq[idx] = encoder_zero_rad
        a1, b1 = points(dq)
        f1 = fit_rigid_transform(a1, b1)
        dt, dr = _pose_delta(fit, f1)
        vectors.append(np.concatenate([dt, dr]))
        cov_t += np.outer(dt, dt)
        cov_r += np.outer(dr, dr)
        sources.append(Source(f"encoder zero {names[j]}", math.degrees(encoder_zero_rad), "deg",
                              False, float(np.linalg.norm(dt)) * 1000.0,
                              math.degrees(float(np.linalg.norm(dr)))))  # fmt: skip
    out = TouchFit(fit, a, b, [0.0] * len(a), math.nan, math.nan, math.nan, math.nan, sources,
                   cov_t, cov_r)  # fmt: skip
    out.bound_translation_mm = _bound(cov_t) * 1000.0
    out.bound_rotation_deg = math.degrees(_bound(cov_r))
    out.source_vectors = np.array(vectors).reshape(-1, 6)
    out.scatter = _scatter(fit, a, b, scale)
    return out
