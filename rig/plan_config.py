"""The capture-plan config: which parts to shoot, at which angles, lights and exposures."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from rig.configfile import StrictModel

Part = Literal["sensor", "intrinsics", "empty", "lights", "object"]
SILHOUETTE_PARTS = ("empty", "object")  # the parts that shoot the silhouettes' angles too


class Angles(StrictModel):
    """Turntable angles: an explicit list or a count spread evenly over a full turn."""

    angles_deg: list[float] | None = Field(
        None, min_length=1, description="explicit turntable angles, deg, in [0, 360)"
    )
    count: int | None = Field(None, ge=1, le=3600, description="evenly spaced angles from 0 deg")

    @model_validator(mode="after")
    def _one_of(self) -> Angles:
        if (self.angles_deg is None) == (self.count is None):
            raise ValueError("give exactly one of angles_deg and count")
        for a in self.angles_deg or []:
            if not 0 <= a < 360:
                raise ValueError(f"angles must be in [0, 360) deg, found {a}")
        _distinct(self.angles_deg or [], "angles_deg")
        return self

    def resolved_deg(self) -> list[float]:
        """The angles in degrees, in plan order."""
        if self.angles_deg is not None:
            return list(self.angles_deg)
        assert self.count is not None
        return [360.0 * i / self.count for i in range(self.count)]


class Silhouettes(Angles):
    """More turntable angles for the object's outline: the empty and object parts shoot them
    too, under a few of the plan's LEDs, so that the masks, the visual hull and the scan's
    registration see the object from more sides than the full views give. Angles that are
    already turntable angles add nothing."""

    channels: list[Annotated[int, Field(ge=1, le=64)]] = Field(
        min_length=1, description="SCPI channels lit one at a time at these angles, each one "
        "of [lights].channels; a pixel counts as plate where one of them shows it lit and "
        "unchanged, so take several from different sides"
    )

    exposures_s: list[Annotated[float, Field(gt=0, le=3600)]] | None = Field(
        None, min_length=1, description="bracket at these angles, s, increasing (None: "
        "[bracket]); an outline needs less range than the reflectance does"
    )

    @model_validator(mode="after")
    def _distinct_channels(self) -> Silhouettes:
        _distinct(self.channels, "channels")
        if self.exposures_s is not None and sorted(self.exposures_s) != list(self.exposures_s):
            raise ValueError(f"exposures_s must be increasing, got {self.exposures_s}")
        _distinct(self.exposures_s or [], "exposures_s")
        return self


class Lights(StrictModel):
    """Which LED channels to light, one at a time, and at what current."""

    channels: list[Annotated[int, Field(ge=1, le=64)]] = Field(
        min_length=1, description="SCPI channel numbers, 1-based, lit one at a time"
    )
    current_a: float = Field(gt=0, le=10, description="drive current of the lit channel, A")

    @model_validator(mode="after")
    def _distinct_channels(self) -> Lights:
        _distinct(self.channels, "channels")
        return self


def _distinct(values: list, key: str) -> None:
    """A list where each value may appear once (a repeat would shoot the same view twice)."""
    seen = set()
    for v in values:
        if v in seen:
            raise ValueError(f"{key}: {v} appears more than once in {values}")
        seen.add(v)


class Bracket(StrictModel):
    """The exposure bracket shot per view and light; only the shutter varies."""

    exposures_s: list[Annotated[float, Field(gt=0, le=3600)]] = Field(
        min_length=1, description="nominal shutter times, s, increasing"
    )

    @model_validator(mode="after")
    def _increasing(self) -> Bracket:
        if sorted(self.exposures_s) != list(self.exposures_s):
            raise ValueError(f"exposures_s must be increasing, got {self.exposures_s}")
        _distinct(self.exposures_s, "exposures_s")
        return self


class Metering(StrictModel):
    """Optional metering shots that choose the bracket per view."""

    enabled: bool = Field(False, description="meter before each view and replace the bracket")
    target_snr: float = Field(20.0, gt=0, le=1000, description="SNR dark regions must reach")
    max_exposure_s: float = Field(2.0, gt=0, le=60, description="longest allowed shutter, s")
    ev_step: float = Field(1.5, gt=0, le=4, description="spacing of bracket frames, EV")
    min_exposure_s: float = Field(1 / 8000, gt=0, le=1, description="shortest shutter, s")
    dark_percentile: float = Field(
        10.0, gt=0, lt=50, description="percentile of the lit photosites that counts as dark"
    )
    gain_dn_per_e: float = Field(
        0.55, gt=0, le=100, description="sensor gain for the SNR estimate, DN per electron"
    )
    max_frames: int = Field(8, ge=1, le=16, description="most frames a metered bracket gets")


class SpheresPart(StrictModel):
    """The lights part's own current and bracket: a chrome sphere's mirror image of an LED is
    thousands of times brighter than any diffuse surface, and light calibration needs its
    centre from an unclipped frame."""

    current_a: float | None = Field(
        None, gt=0, le=10, description="LED current for the sphere shots, A (None: [lights])"
    )
    exposures_s: list[Annotated[float, Field(gt=0, le=3600)]] | None = Field(
        None, min_length=1, description="bracket of the sphere shots, s, increasing "
        "(None: [bracket])"
    )

    @model_validator(mode="after")
    def _increasing(self) -> SpheresPart:
        if self.exposures_s is not None and sorted(self.exposures_s) != list(self.exposures_s):
            raise ValueError(f"exposures_s must be increasing, got {self.exposures_s}")
        _distinct(self.exposures_s or [], "exposures_s")
        return self


class SensorPart(StrictModel):
    """The sensor part: frame pairs of a still, lit scene at several exposures and a pair of
    dark frames, for the photon-transfer measurement of gain, read noise and levels."""

    exposures_s: list[Annotated[float, Field(gt=0, le=60)]] = Field(
        min_length=3, description="exposure levels, s, increasing; two frames each"
    )
    light_channels: list[int] = Field(min_length=1, description="channels lit for the pairs")
    current_a: float = Field(0.5, gt=0, le=10, description="current of each lit channel, A")
    dark_exposure_s: float = Field(0.01, gt=0, le=60, description="dark pair exposure, s")

    @model_validator(mode="after")
    def _increasing(self) -> SensorPart:
        if sorted(self.exposures_s) != list(self.exposures_s):
            raise ValueError(f"exposures_s must be increasing, got {self.exposures_s}")
        return self


class IntrinsicsPart(StrictModel):
    """The intrinsics part: a board shown to the camera in several poses."""

    poses: int = Field(12, ge=3, le=200, description="number of board poses")
    exposure_s: float = Field(0.02, gt=0, le=30, description="shutter for board shots, s")
    light_channels: list[int] = Field(
        min_length=1, description="channels lit together for board shots"
    )
    current_a: float = Field(0.5, gt=0, le=10, description="current of each lit channel, A")


class PlanConfig(StrictModel):
    """A capture plan: the parts of a session and their angles, lights and brackets."""

    name: str = Field(description="plan name written into every output")
    parts: list[Part] = Field(
        min_length=1, description="parts to shoot, in order: sensor, intrinsics, empty (the "
        "plate without the object, for its silhouettes), lights, object"
    )
    turntable: Angles
    lights: Lights
    bracket: Bracket
    metering: Metering = Field(default_factory=Metering)
    intrinsics: IntrinsicsPart | None = Field(None, description="required if parts has intrinsics")
    spheres: SpheresPart = Field(default_factory=SpheresPart)
    sensor: SensorPart | None = Field(None, description="required if parts has sensor")
    silhouettes: Silhouettes | None = Field(
        None, description="extra angles of the empty and object parts for the outline alone")

    def angles_deg(self) -> list[float]:
        """Every turntable angle by its index in shot names: the turntable's, then the
        silhouettes' that are not among them, deg."""
        angles = self.turntable.resolved_deg()
        if self.silhouettes is None:
            return angles
        known = {round(a, 6) for a in angles}
        return angles + [a for a in self.silhouettes.resolved_deg() if round(a, 6) not in known]

    def turntable_views(self, part: str) -> list[tuple[int, float, list[int]]]:
        """A turntable part's angles as (angle index, angle deg, indices into
        ``lights.channels`` lit there), in shooting order: the plan's order, or by angle
        where the empty and object parts have silhouette angles beside their own."""
        every = list(range(len(self.lights.channels)))
        views = [(a, angle, every) for a, angle in enumerate(self.turntable.resolved_deg())]
        if self.silhouettes is None or part not in SILHOUETTE_PARTS:
            return views
        few = [self.lights.channels.index(c) for c in self.silhouettes.channels]
        extra = list(enumerate(self.angles_deg()))[len(views):]
        return sorted(views + [(a, angle, few) for a, angle in extra], key=lambda v: v[1])

    def current_a(self, part: str) -> float:
        """LED current of a turntable part's shots, A."""
        if part == "lights" and self.spheres.current_a is not None:
            return self.spheres.current_a
        return self.lights.current_a

    def exposures_s(self, part: str, angle_index: int = 0) -> list[float]:
        """Nominal bracket of a turntable part's views at ``angle_index``, s."""
        if part == "lights" and self.spheres.exposures_s is not None:
            return list(self.spheres.exposures_s)
        sil = self.silhouettes
        if sil is not None and sil.exposures_s is not None and part in SILHOUETTE_PARTS and \
                angle_index >= len(self.turntable.resolved_deg()):
            return list(sil.exposures_s)
        return list(self.bracket.exposures_s)

    @model_validator(mode="after")
    def _parts(self) -> PlanConfig:
        if len(set(self.parts)) != len(self.parts):
            raise ValueError(f"parts must not repeat, got {self.parts}")
        if "intrinsics" in self.parts and self.intrinsics is None:
            raise ValueError("parts includes 'intrinsics' but the [intrinsics] table is missing")
        if "sensor" in self.parts and self.sensor is None:
            raise ValueError("parts includes 'sensor' but the [sensor] table is missing")
        if self.silhouettes is not None:
            stray = [c for c in self.silhouettes.channels if c not in self.lights.channels]
            if stray:
                raise ValueError(f"silhouettes.channels: {stray} not in lights.channels "
                                 f"{self.lights.channels}")
        return self
