"""The rig config: each device (kind, port, baud, timeouts), the camera, geometry priors and
calibration targets."""

from __future__ import annotations

import math
import re
from typing import Literal

from pydantic import Field, model_validator

from rig.configfile import StrictModel
from rig.grbl_settings import SETTING_NAMES
from rig.target_config import Targets

MAX_SETTING = 1e6


class SerialPort(StrictModel):
    """Where and how a serial device is reached."""

    port: str = Field(
        description="pyserial URL or device path: /dev/ttyUSB0, a pty path, socket://host:port, "
        "loop://"
    )
    baudrate: int = Field(115200, gt=0, description="line speed in bit/s")
    timeout_s: float = Field(
        1.0, gt=0, le=60, description="reply timeout for a query that takes no device time, s"
    )
    connect_timeout_s: float = Field(
        5.0, gt=0, le=120, description="time allowed for the device to answer after opening, s"
    )
    reconnect_attempts: int = Field(
        5, ge=0, le=100, description="reopen attempts after the port vanishes"
    )
    reconnect_delay_s: float = Field(0.5, ge=0, le=30, description="delay between reopens, s")


class Turntable(SerialPort):
    """A turntable driven by GRBL 1.1 with the plate on one axis configured in degrees."""

    driver: Literal["grbl"] = Field("grbl", description="firmware protocol")
    axis: Literal["X", "Y", "Z"] = Field("X", description="GRBL axis that turns the plate")
    homing: bool = Field(True, description="home ($H) on connect; the firmware boots in alarm")
    approach: Literal["positive", "negative"] = Field(
        "positive", description="direction every target is approached from, to cancel backlash"
    )
    backlash_deg: float = Field(
        2.0, ge=0, le=45, description="overshoot before a final approach against backlash, deg"
    )
    feed_deg_min: float = Field(
        3600.0, gt=0, description="feed rate of moves, deg/min (GRBL caps it at $110)"
    )
    position_tolerance_deg: float = Field(
        0.01, gt=0, le=1, description="largest accepted difference of reported and target angle"
    )
    settle_s: float = Field(0.2, ge=0, le=10, description="wait after motion stops, s")
    firmware: dict[str, float] = Field(
        default_factory=dict,
        description="GRBL settings the rig needs, e.g. \"$100\" = 40.0 (steps per degree); "
        "checked at connect, written by `lumirig devices configure --write`",
    )

    @model_validator(mode="after")
    def _firmware_keys(self) -> Turntable:
        for key, value in self.firmware.items():
            if not re.fullmatch(r"\$\d{1,3}", key) or int(key[1:]) not in SETTING_NAMES:
                raise ValueError(f"firmware: key {key!r} is not a GRBL 1.1 setting such as "
                                 "\"$100\"")
            if not math.isfinite(value) or not 0 <= value <= MAX_SETTING:
                raise ValueError(f"firmware: {key} = {value!r} is not a value GRBL stores "
                                 f"(0 to {MAX_SETTING:g})")
        wanted = self.firmware_settings()
        if wanted.get(20):
            raise ValueError("firmware: \"$20\" = 1 (soft limits) cannot work on a turntable: "
                             "its forward-only moves leave the soft-limit space [-$130, 0]; "
                             "set it to 0")
        if wanted.get(21) and self.homing:
            raise ValueError("firmware: \"$21\" = 1 (hard limits) with homing on: the plate's "
                             "once-per-turn switch would stop every turn in ALARM:1; set it "
                             "to 0")
        return self

    def firmware_settings(self) -> dict[int, float]:
        """``firmware`` keyed by setting number."""
        return {int(k[1:]): v for k, v in self.firmware.items()}


class LedChannel(StrictModel):
    """One LED channel of the light: its limits and where it is believed to be."""

    index: int = Field(ge=1, le=64, description="SCPI channel number, 1-based")
    name: str = Field(description="label used in logs and file names")
    max_current_a: float = Field(gt=0, le=10, description="largest current the LED takes, A")
    position_m: list[float] | None = Field(
        None, min_length=3, max_length=3, description="prior LED position in world frame, m"
    )


class Light(SerialPort):
    """A multi-channel LED driver speaking SCPI."""

    driver: Literal["scpi"] = Field("scpi", description="command protocol")
    identity: str = Field(
        description="substring that *IDN? must contain, e.g. the maker and model"
    )
    settle_s: float = Field(0.05, ge=0, le=10, description="wait after switching before a shot, s")
    channels: list[LedChannel] = Field(min_length=1, description="the channels in use")

    @model_validator(mode="after")
    def _unique_channels(self) -> Light:
        seen = [c.index for c in self.channels]
        if len(seen) != len(set(seen)):
            raise ValueError(f"channel indices must be unique, got {seen}")
        return self


class Camera(StrictModel):
    """The camera and its fixed settings; only the shutter varies within a bracket."""

    backend: Literal["gphoto2", "simulated"] = Field(description="camera driver")
    model: str | None = Field(None, description="substring the camera's model name must contain")
    port: str | None = Field(None, description="gphoto2 port such as usb:001,004; None: autodetect")
    iso: int = Field(100, gt=0, le=409600, description="ISO sensitivity")
    aperture: str | None = Field(
        None, description="f-number, e.g. '8' (matched to the camera's choice, 'f/8' on a "
        "f-number widget)")
    image_format: str = Field(
        "RAW", description="image format or quality choice; 'RAW' is the one raw-only choice "
        "(NEF (Raw) on a Nikon). Each downloaded file is checked against it (raw or JPEG)")
    capture_target: Literal["sdram", "card"] = Field(
        "sdram", description="where the camera stores the shot before download"
    )
    delete_from_card: bool = Field(
        True, description="delete each file on the camera after download"
    )
    timeout_s: float = Field(30.0, gt=0, le=600, description="capture-and-download timeout, s")
    busy_retries: int = Field(5, ge=0, le=50, description="retries on gphoto2 error -110 (busy)")
    skip_settings: list[Literal["iso", "aperture", "imageformat", "capturetarget"]] = Field(
        [], description="settings to leave alone when the camera has no such widget (a virtual "
        "or fixed-setting camera); the journal records which were applied"
    )
    shutter_rel: float = Field(
        0.002, ge=0, le=0.2, description="relative standard deviation of a shutter time about "
        "its nominal value (the maker's figure, or measured)"
    )
    busy_backoff_s: float = Field(0.2, gt=0, le=10, description="first retry delay, doubled, s")


class Geometry(StrictModel):
    """Priors on the rig's geometry, used to initialise calibration."""

    camera_distance_m: float = Field(0.6, gt=0, le=10, description="camera to plate centre, m")
    camera_elevation_deg: float = Field(
        30.0, ge=0, le=90, description="camera height angle above the plate, deg"
    )
    plate_diameter_m: float = Field(0.3, gt=0, le=5, description="turntable plate diameter, m")


class Simulation(StrictModel):
    """How `lumirig sim serve` builds the virtual rig behind the ports above."""

    scene: str = Field(description="scene config file, relative to the rig config or absolute")
    time_scale: float = Field(
        1.0, gt=0, le=1000, description="simulated seconds per wall-clock second"
    )
    seed: int = Field(0, ge=0, description="seed of every random choice in the simulator")
    firmware: Literal["configured", "factory", "blank"] = Field(
        "configured", description="what the emulated GRBL's EEPROM holds: the factory defaults "
        "with turntable.firmware written (as a lab sets up a board once), the factory defaults, "
        "or nothing (the first boot says error:7 and restores the defaults)",
    )
    plate_start_deg: float = Field(
        0.0, ge=0, lt=360, description="physical plate angle at power-up, deg"
    )
    switch_deg: float = Field(
        0.0, ge=0, lt=360, description="physical plate angle where the homing switch closes, deg"
    )
    homing_build: Literal["stock", "x-only"] = Field(
        "stock", description="the homing cycles the emulated GRBL was built with: stock 1.1h "
        "(Z, then X and Y together, so it needs switches on Y and Z as well) or "
        "HOMING_CYCLE_0 (1<<X_AXIS) alone, as a one-switch turntable needs",
    )
    extra_switches: list[Literal["Y", "Z"]] = Field(
        [], description="axes besides the plate's with a homing switch wired (a turntable has "
        "none; a stock build homes Y and Z too)",
    )


class RigConfig(StrictModel):
    """A complete rig: turntable, light, camera, geometry priors, and optionally a simulator."""

    name: str = Field(description="rig name written into every output")
    turntable: Turntable
    light: Light
    camera: Camera
    geometry: Geometry = Field(default_factory=Geometry)
    targets: Targets | None = Field(None, description="calibration targets (needed to calibrate)")
    simulation: Simulation | None = Field(None, description="present for a simulated rig")
