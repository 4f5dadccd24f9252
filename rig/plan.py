"""Capture plans as data: the ordered shots of a session; plans never touch a device."""

from __future__ import annotations

from dataclasses import dataclass

from rig.capture_dir import ShotKey
from rig.errors import ConfigError
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig

BUILT_PARTS = ("lights", "object")


@dataclass(frozen=True)
class Shot:
    """One planned exposure: where it goes, the turntable angle (deg), the SCPI channel lit at
    ``current_a`` (A), and the nominal exposure (s)."""

    key: ShotKey
    angle_deg: float
    channel: int
    current_a: float
    exposure_s: float


def plan_shots(plan: PlanConfig) -> list[Shot]:
    """Every shot of the plan's built parts, ordered to minimise motion: all LEDs and the
    whole bracket at one angle before the next move, and within an angle every exposure of
    one LED before switching LEDs."""
    shots = []
    angles = plan.turntable.resolved_deg()
    for part in plan.parts:
        if part not in BUILT_PARTS:
            continue
        for a, angle in enumerate(angles):
            for li, channel in enumerate(plan.lights.channels):
                for e, exposure in enumerate(plan.bracket.exposures_s):
                    shots.append(Shot(ShotKey(part, a, li, e), angle, channel,
                                      plan.lights.current_a, exposure))
    return shots


def check_plan(plan: PlanConfig, rig: RigConfig, plan_path: str = "plan") -> list[str]:
    """Problems that must stop a session before anything moves (empty: none)."""
    problems = []
    channels = {c.index: c for c in rig.light.channels}
    for i, ch in enumerate(plan.lights.channels):
        if ch not in channels:
            problems.append(f"{plan_path}: lights.channels[{i}]: channel {ch} is not in the "
                            f"rig's light.channels {sorted(channels)}")
        elif plan.lights.current_a > channels[ch].max_current_a:
            problems.append(f"{plan_path}: lights.current_a: {plan.lights.current_a} A is above "
                            f"channel {ch} ({channels[ch].name})'s max_current_a "
                            f"{channels[ch].max_current_a} A")
    unbuilt = [p for p in plan.parts if p not in BUILT_PARTS]
    if unbuilt:
        problems.append(f"{plan_path}: parts: {unbuilt} cannot be captured yet (board poses "
                        f"are not built); use parts = {list(BUILT_PARTS)}")
    return problems


def require_valid(plan: PlanConfig, rig: RigConfig, plan_path: str) -> None:
    """Raise a ConfigError listing every problem of :func:`check_plan`."""
    problems = check_plan(plan, rig, plan_path)
    if problems:
        raise ConfigError("\n".join(problems))
