"""Capture plans as data: the ordered shots of a session; plans never touch a device."""

from __future__ import annotations

from dataclasses import dataclass

from rig.capture_dir import ShotKey
from rig.errors import ConfigError
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig


@dataclass(frozen=True)
class Shot:
    """One planned exposure: where it goes, the turntable angle (deg), the SCPI channels lit
    at ``current_a`` (A) each, the nominal exposure (s), and for intrinsics shots the board
    pose the operator must set up first."""

    key: ShotKey
    angle_deg: float
    channels: tuple[int, ...]
    current_a: float
    exposure_s: float
    board_pose: int | None = None


def plan_shots(plan: PlanConfig) -> list[Shot]:
    """Every shot of the plan, part by part, ordered to minimise motion: all LEDs and the
    whole bracket at one angle before the next move, and within an angle every exposure of
    one LED before switching LEDs; the empty and object parts visit the silhouettes' angles
    too, in order of angle (:meth:`PlanConfig.turntable_views`). Intrinsics shots are one per
    board pose, at angle 0."""
    shots = []
    for part in plan.parts:
        if part == "sensor":
            shots += sensor_shots(plan)
            continue
        if part == "intrinsics":
            assert plan.intrinsics is not None
            ip = plan.intrinsics
            shots += [Shot(ShotKey(part, pose, 0, 0), 0.0, tuple(ip.light_channels),
                           ip.current_a, ip.exposure_s, pose) for pose in range(ip.poses)]
            continue
        for a, angle, lights in plan.turntable_views(part):
            for li in lights:
                for e, exposure in enumerate(plan.exposures_s(part, a)):
                    shots.append(Shot(ShotKey(part, a, li, e), angle,
                                      (plan.lights.channels[li],), plan.current_a(part),
                                      exposure))
    return shots


def sensor_shots(plan: PlanConfig) -> list[Shot]:
    """The sensor part at angle 0: per exposure level ``a`` two lit frames ``(a, 0, 0)`` and
    ``(a, 0, 1)``, then the dark pair ``(levels, 1, 0)`` and ``(levels, 1, 1)`` with every
    light off."""
    sp = plan.sensor
    assert sp is not None
    lit = tuple(sp.light_channels)
    shots = [Shot(ShotKey("sensor", a, 0, k), 0.0, lit, sp.current_a, t)
             for a, t in enumerate(sp.exposures_s) for k in range(2)]
    dark = len(sp.exposures_s)
    return shots + [Shot(ShotKey("sensor", dark, 1, k), 0.0, (), sp.current_a,
                         sp.dark_exposure_s) for k in range(2)]


def check_plan(plan: PlanConfig, rig: RigConfig, plan_path: str = "plan") -> list[str]:
    """Problems that must stop a session before anything moves (empty: none)."""
    problems = []
    channels = {c.index: c for c in rig.light.channels}
    groups = [("lights", "channels", plan.lights.channels, plan.lights.current_a)]
    if "intrinsics" in plan.parts and plan.intrinsics is not None:
        groups.append(("intrinsics", "light_channels", plan.intrinsics.light_channels,
                       plan.intrinsics.current_a))
    if "sensor" in plan.parts and plan.sensor is not None:
        groups.append(("sensor", "light_channels", plan.sensor.light_channels,
                       plan.sensor.current_a))
    for table, key, chans, _ in groups:
        problems += [f"{plan_path}: {table}.{key}[{i}]: channel {ch} is not in the rig's "
                     f"light.channels {sorted(channels)}"
                     for i, ch in enumerate(chans) if ch not in channels]
    if "lights" in plan.parts and plan.spheres.current_a is not None:
        groups.append(("spheres", "", plan.lights.channels, plan.spheres.current_a))
    for table, _, chans, current in groups:
        for ch in chans:
            if ch in channels and current > channels[ch].max_current_a:
                problems.append(f"{plan_path}: {table}.current_a: {current} A is above channel "
                                f"{ch} ({channels[ch].name})'s max_current_a "
                                f"{channels[ch].max_current_a} A")
    return problems


def require_valid(plan: PlanConfig, rig: RigConfig, plan_path: str) -> None:
    """Raise a ConfigError listing every problem of :func:`check_plan`."""
    problems = check_plan(plan, rig, plan_path)
    if problems:
        raise ConfigError("\n".join(problems))


@dataclass(frozen=True)
class ViewPlan:
    """A (part, angle, light) view whose bracket metering chooses when it is reached."""

    part: str
    angle_index: int
    light_index: int
    angle_deg: float
    channels: tuple[int, ...]
    current_a: float

    def shots(self, bracket: list[float]) -> list[Shot]:
        """The view's shots for a chosen bracket."""
        return [Shot(ShotKey(self.part, self.angle_index, self.light_index, e), self.angle_deg,
                     self.channels, self.current_a, t) for e, t in enumerate(bracket)]


def metered(plan: PlanConfig, part: str) -> bool:
    """Whether metering chooses ``part``'s brackets (when enabled): the turntable parts,
    except the lights part when ``[spheres]`` gives it a bracket of its own (a bracket metered
    for the plate's dark regions clips the spheres' highlights, which light calibration
    needs unclipped)."""
    if part in ("intrinsics", "sensor"):
        return False
    return not (part == "lights" and plan.spheres.exposures_s is not None)


def plan_views(plan: PlanConfig) -> list[ViewPlan]:
    """The metered parts' views in shooting order (see :func:`metered`)."""
    return [ViewPlan(part, a, li, angle, (plan.lights.channels[li],), plan.current_a(part))
            for part in plan.parts if metered(plan, part)
            for a, angle, lights in plan.turntable_views(part)
            for li in lights]
