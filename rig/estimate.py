"""How long a capture session takes and how much disk it needs, from the plan and the rig's
device settings, before anything is connected (``lumirig capture --dry-run``)."""

from __future__ import annotations

from dataclasses import dataclass

from rig.plan import plan_shots
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig
from rig.turntable import move_time_s

RAW_HEADER_BYTES = 16384
GPHOTO2_SHOT_BYTES = 30 * 1024**2  # a 20-MP body's lossless raw
GPHOTO2_PIXELS = 20_000_000
SIMULATED_PIXELS = 640 * 480  # the scene camera's default
# A view's EXR: RGB, saturated, sigma and valid_frames in float32 (24 bytes a pixel), RLE
# compressed; 18.5 and 20.2 bytes a pixel measured on the full and quick demos' views.
EXR_BYTES_PER_PX = 21
DOWNLOAD_S = {"simulated": 0.3, "gphoto2": 1.5}
RAMP_S = 0.5
STILL_PARTS = ("intrinsics", "sensor")


@dataclass(frozen=True)
class Estimate:
    """Seconds of turntable moves (with settling) and of views (exposures, downloads, light
    settling), the bytes of the raw files and of the HDR images ``lumirig hdr`` makes of
    them."""

    moves_s: float
    views_s: float
    bytes: int
    hdr_bytes: int

    @property
    def seconds(self) -> float:
        """The whole session, s."""
        return self.moves_s + self.views_s


def move_s(rig: RigConfig, distance_deg: float) -> float:
    """One move of ``distance_deg`` at ``turntable.feed_deg_min``: a trapezoid with the
    acceleration ``turntable.firmware`` gives for the axis (``$12x``) and the rate capped at
    its ``$11x``; without them, the cruise time plus :data:`RAMP_S`."""
    tt = rig.turntable
    axis = "XYZ".index(tt.axis)
    fw = tt.firmware_settings()
    rate = min(tt.feed_deg_min, fw.get(110 + axis, tt.feed_deg_min))
    accel = fw.get(120 + axis)
    if accel is None:
        return abs(distance_deg) * 60.0 / rate + RAMP_S
    return move_time_s(distance_deg, rate, accel)


def estimate(rig: RigConfig, plan: PlanConfig, n_shots: int, pixels: int | None = None
             ) -> Estimate:
    """The session of ``plan`` (``n_shots`` shots) on ``rig``: every part that turns the plate
    visits its angles (:meth:`PlanConfig.turntable_views`) forwards from 0, settling after
    each move; every view (part, angle, LED) exposes its bracket, downloads each frame and
    settles the light once, and becomes one EXR; the views' time and bytes are scaled to
    ``n_shots`` of the plan's shots. ``pixels``: the camera's (the simulated scene's width
    times height; None: :data:`SIMULATED_PIXELS` or, for a real camera,
    :data:`GPHOTO2_PIXELS`)."""
    tt = rig.turntable

    def one_pass(part: str) -> float:
        angles = [angle for _, angle, _ in plan.turntable_views(part)]
        return sum(move_s(rig, (b - a) % 360) + tt.settle_s
                   for a, b in zip([0.0, *angles], angles, strict=False))

    moves = sum(one_pass(p) for p in plan.parts if p not in STILL_PARTS)
    shots = plan_shots(plan)
    views = {(s.key.part, s.key.angle, s.key.light) for s in shots}
    views_s = sum(s.exposure_s for s in shots) + DOWNLOAD_S[rig.camera.backend] * len(shots) \
        + rig.light.settle_s * len(views)
    share = n_shots / max(1, len(shots))
    if rig.camera.backend == "simulated":
        pixels = pixels or SIMULATED_PIXELS
        shot_bytes = 2 * pixels + RAW_HEADER_BYTES  # 16-bit CFA samples
    else:
        pixels = pixels or GPHOTO2_PIXELS
        shot_bytes = GPHOTO2_SHOT_BYTES
    return Estimate(moves, views_s * share, n_shots * shot_bytes,
                    int(len(views) * share * pixels * EXR_BYTES_PER_PX))
