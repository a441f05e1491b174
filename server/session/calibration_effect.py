"""What a base calibration's uncertainty does to a two-arm task.

The task frame sits on the workpiece the part arm holds, so an error of the base pose moves it:
a rotation error δθ of the base turns the frame by δθ and moves its origin by δθ × (the lever from
the part arm's base to the frame) besides the base's own translation error. The two are
correlated (the touches pin the base best near the spheres), so the frame's bound is the fit's
covariance moved to the frame's origin (`TouchFit.translation_bound_at`), not their sum. While the tool moves
along the contour at speed v, a frame turned by δθ commands a spurious velocity of about
v·sin δθ into the surface; the force loop (k_f, compliance K_c) answers it with a steady force
error of about K_c · v·sin δθ / k_f (DESIGN §6: an environment speed v_e leaves k_s v_e / k_f).

`task_effects(bound_mm, bound_deg)` carries a calibration's 95 % bound into every shipped
two-arm preset (redundancy `relative` or `feedforward`, the part held by the part arm): the
frame's bound [mm, °] at the preset's start, the spurious normal velocity and force at its
tracking speed, beside the force setpoint that error disturbs. Bounds, not measurements: the
worst alignment of the errors is assumed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from scenes.arms import TOOLS
from server.control.kinematics import DualArmModel
from server.session.installation import controller_layout
from server.session.plant_config import pose_from_spec
from task_library.schema import TRANSLATIONS, Preset


@dataclass(frozen=True)
class TaskEffect:
    preset: str
    lever_m: float  # part-arm base → the workpiece frame at the start
    frame_translation_mm: float
    frame_rotation_deg: float
    speed_mm_s: float  # the fastest velocity-controlled direction of its moves in contact
    normal_velocity_mm_s: float  # v · sin δθ
    force_error_n: float  # K_c · v sin δθ / k_f
    force_setpoint_n: float  # the largest force setpoint of those moves

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def workpiece_point_tb(preset: Preset) -> tuple[np.ndarray, float]:
    """(the workpiece frame's origin at the start, tool-base frame; its lever [m] from the part
    arm's base)."""
    c = preset.cell
    layout, _ = controller_layout(c)
    kin = DualArmModel(
        layout=layout, tool=TOOLS[c.tool], holder=c.holder,
        workpiece_in_holder=pose_from_spec(c.workpiece_pose),
    )  # fmt: skip
    q = kin.home()
    if preset.start.part_arm_deg is not None:
        q[kin.arms["part_arm"].cols] = np.deg2rad(preset.start.part_arm_deg)
    p_wp = kin.forward(q, "workpiece")[:3, 3]
    T_tb_w = np.linalg.inv(layout.tool_arm_base.matrix())
    lever = float(np.linalg.norm(p_wp - layout.part_arm_base.matrix()[:3, 3]))
    return (T_tb_w @ np.append(p_wp, 1.0))[:3], lever


def task_effect(
    preset: Preset, bound_mm: float, bound_deg: float, bound_at: Any = None
) -> TaskEffect | None:
    """The bound's effect on one preset; None for a single-arm or table-held task."""
    if preset.redundancy.mode == "single" or preset.cell.holder != "part_arm":
        return None
    speed, force, k_c, k_f = 0.0, 0.0, 5.0, 8.0
    for m in preset.moves:
        dirs = [getattr(m.directions, a) for a in TRANSLATIONS]
        forces = [abs(d.force_n) for d in dirs if d is not None and d.is_force]
        if not forces:
            continue  # not in contact: a frame error costs nothing there
        v = max(
            (abs(d.velocity_mm_s) for d in dirs if d is not None and not d.is_force), default=0.0
        )
        if v >= speed:
            speed, k_c, k_f = v, m.gains.compliance_n_mm, m.gains.force_gain_per_s
        force = max(force, *forces)
    if force == 0.0:
        return None  # no move in contact: nothing a frame error disturbs
    x_tb, lever = workpiece_point_tb(preset)
    dtheta = math.radians(bound_deg)
    v_n = speed * math.sin(dtheta)
    # the bound where the frame is (the fit's covariance moved there), else the worst alignment
    frame_mm = bound_at(x_tb) if bound_at is not None else bound_mm + dtheta * lever * 1000.0
    return TaskEffect(
        preset=preset.name,
        lever_m=lever,
        frame_translation_mm=frame_mm,
        frame_rotation_deg=bound_deg,
        speed_mm_s=speed,
        normal_velocity_mm_s=v_n,
        force_error_n=k_c * v_n / k_f,
        force_setpoint_n=force,
    )


def task_effects(bound_mm: float, bound_deg: float, bound_at: Any = None) -> list[TaskEffect]:
    """Every shipped two-arm preset's effect (see the module docstring); `bound_at(x_tb)`: the
    translation bound at a point (`TouchFit.translation_bound_at`)."""
    from task_library.storage import list_presets, load

    out = []
    for entry in list_presets():
        if entry.source != "shipped":
            continue
        try:
            preset = load(entry.name)
        except Exception:
            continue
        eff = task_effect(preset, bound_mm, bound_deg, bound_at)
        if eff is not None:
            out.append(eff)
    return out
