"""The cell file: how a robot cell's ros2_control interface is named (TOML, validated).

It mirrors what a driver's launch and controller files set up: per arm the joint names (in
Duet's order A1..A6; the joint states may list them in any order), the `joint_states` topic
(joint_state_broadcaster), the `forward_velocity_controller` the velocities go to (it listens on
`<controller>/commands`), and for the tool arm the F/T wrench topic (force_torque_sensor_broadcaster)
with the `frame_id` its messages carry. Plus the control period and when the link counts as lost.

Shipped: `cells/duet_plant.toml` (Duet's own plant, `duet plant`; the default of `--cell ros2`)
and `cells/ur5e_pair.toml` (two UR5e under ur_robot_driver). Errors name the field.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from scenes.errors import DuetError

CELLS_DIR = Path(__file__).parent / "cells"
DEFAULT_CELL_FILE = CELLS_DIR / "duet_plant.toml"

Topic = Annotated[str, Field(pattern=r"^/[A-Za-z0-9_/~]*[A-Za-z0-9_]$")]


class CellFileError(DuetError, ValueError):
    """A cell file that cannot be read or does not validate (the message names the field)."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class ArmLink(_Strict):
    """One arm's driver: its joints, where their states come from, where commands go."""

    joints: Annotated[list[Annotated[str, Field(min_length=1)]], Field(min_length=6, max_length=6)]
    joint_states: Topic = "/joint_states"
    controller: Topic  # a forward_velocity_controller (JointGroupVelocityController)

    @property
    def commands_topic(self) -> str:
        return f"{self.controller}/commands"

    @model_validator(mode="after")
    def _unique(self) -> ArmLink:
        if len(set(self.joints)) != len(self.joints):
            raise ValueError(f"joints: a name is listed twice in {self.joints}")
        return self


class WrenchLink(_Strict):
    """The tool arm's F/T sensor: the force the flange side exerts on the tool side, in the
    sensor frame at its origin (Duet's raw-reading convention)."""

    topic: Topic
    frame_id: Annotated[str, Field(min_length=1)]


class Link(_Strict):
    """When the link to the cell counts as lost (outcome `link_lost`, zeros published)."""

    # a joint state or wrench older than this many periods is stale (lock-step: its stamp
    # against the period's; realtime: its arrival against the wall clock)
    stale_periods: Annotated[float, Field(gt=0.0)] = 2.0
    # lock-step: no new joint state within this wall time after a command → the plant is gone
    lockstep_timeout_s: Annotated[float, Field(gt=0.0)] = 5.0
    # before a run: the first joint states and wrench must arrive within this
    connect_timeout_s: Annotated[float, Field(gt=0.0)] = 10.0


class Reset(_Strict):
    """`reset(q)` on the cell: nothing when the arms stand within `tolerance_deg` of q, else a
    joint move (quintic, every joint at most `max_speed_deg_s`), then `settle_s` at rest."""

    tolerance_deg: Annotated[float, Field(gt=0.0, le=5.0)] = 0.5
    max_speed_deg_s: Annotated[float, Field(gt=0.0, le=30.0)] = 10.0
    settle_s: Annotated[float, Field(ge=0.0, le=5.0)] = 0.2


class CellFile(_Strict):
    description: str = ""
    # lockstep: the plant runs one period per command set and stamps its messages with its own
    # (simulated) clock; realtime: the robot runs on the wall clock whatever Duet does
    sync: Literal["lockstep", "realtime"]
    control_period_ms: Annotated[float, Field(gt=0.0, le=20.0)]
    tool_arm: ArmLink
    part_arm: ArmLink
    wrench: WrenchLink
    link: Link = Link()
    reset: Reset = Reset()
    node_name: Annotated[str, Field(pattern=r"^[A-Za-z][A-Za-z0-9_]*$")] = "duet"

    @property
    def control_period_s(self) -> float:
        return self.control_period_ms / 1000.0

    @property
    def arms(self) -> tuple[ArmLink, ArmLink]:
        return (self.tool_arm, self.part_arm)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The 12 joint names in Duet's order [tool_arm A1..A6, part_arm A1..A6]."""
        return (*self.tool_arm.joints, *self.part_arm.joints)

    @model_validator(mode="after")
    def _distinct(self) -> CellFile:
        both = set(self.tool_arm.joints) & set(self.part_arm.joints)
        if both:
            raise ValueError(f"part_arm.joints: {sorted(both)} also belong to tool_arm")
        if self.tool_arm.controller == self.part_arm.controller:
            raise ValueError(
                f"part_arm.controller: {self.part_arm.controller!r} is the tool arm's too; each "
                "arm's forward_velocity_controller has a name of its own"
            )
        return self


def _field(loc: tuple) -> str:
    return ".".join(str(p) for p in loc) or "(file)"


def load_cell_file(path: str | Path | None = None) -> CellFile:
    """The cell file at path (default: Duet's own plant's). CellFileError naming the field."""
    p = Path(path) if path is not None else DEFAULT_CELL_FILE
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise CellFileError(f"cell file {p}: cannot read it ({e.strerror or e})") from None
    except tomllib.TOMLDecodeError as e:
        raise CellFileError(f"cell file {p}: not valid TOML ({e})") from None
    try:
        return CellFile.model_validate(data)
    except ValidationError as e:
        msgs = [f"{_field(err['loc'])}: {err['msg']}" for err in e.errors()]
        raise CellFileError(f"cell file {p}: " + "; ".join(msgs)) from None
