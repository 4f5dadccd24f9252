"""``lumirig render``: a reconstruction rendered under a calibrated view, or with the plate at
any angle of the calibrated turntable, lit by a calibrated LED; written as EXR (HDR units) and
tone-mapped PNG, beside the captured image where there is one."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reconstruct.gbuffer import SampleRays
from reconstruct.inputs import Inputs, load_inputs
from reconstruct.picture import png_bytes, srgb8
from reconstruct.provenance import check_inputs, recorded_capture, recorded_mesh
from reconstruct.reconstruction import BASES, LUMITEXELS, PROJECTION, load_mesh
from reconstruct.rendering import Reconstruction, render, surface_hits
from reconstruct.resample import ObjectScene
from rig import __version__
from rig.atomic import write_atomic
from rig.errors import LumirigError
from rig.exr import read_exr, write_exr


@dataclass(frozen=True)
class Rendered:
    """The files written (``compare`` None without a captured image), and the RMS against
    the captured image (DN/s) over the pixels known in both and unsaturated (None where there
    is no captured image or no such pixel)."""

    exr: Path
    png: Path
    compare: Path | None
    rms_vs_captured: float | None


@dataclass(frozen=True)
class Relightable:
    """A reconstruction ready to render, loaded once for any number of views: its output
    directory, inputs (calibration and HDR images), the rasterized mesh and occluders, the
    camera's pixel-centre rays and the per-lumitexel BRDFs."""

    out: Path
    inputs: Inputs
    scene: ObjectScene
    rays: SampleRays
    rec: Reconstruction

    @classmethod
    def load(cls, out: Path, inputs: Inputs | None = None) -> Relightable:
        """Read the outputs of ``lumirig reconstruct`` in ``out`` (``inputs``: the ones
        reconstruction already loaded; else read again from the capture and calibration
        recorded in the lumitexels)."""
        out = Path(out)
        missing = [n for n in (LUMITEXELS, PROJECTION, BASES) if not (out / n).is_file()]
        if missing:
            raise LumirigError(f"{out}: not a finished reconstruction (no {', '.join(missing)}); "
                               "give the folder `lumirig reconstruct` wrote (DIR/reconstruction)")
        with np.load(out / LUMITEXELS) as data:
            meta = json.loads(str(data["meta_json"]))
            positions = data["position"]
        capture = recorded_capture(meta, out)
        if inputs is None:
            inputs = load_inputs(capture, capture / meta["stamp"]["inputs"]["calibration"])
        check_inputs(meta, inputs.digest, capture, out)
        mesh = recorded_mesh(meta, capture, out)
        projection = np.load(out / PROJECTION)
        rec = Reconstruction(positions, projection["labels"], projection["weights"],
                             np.array(json.loads((out / BASES).read_text())["bases"]))
        return cls(out, inputs, ObjectScene(load_mesh(mesh), inputs.occluders),
                   SampleRays.build(inputs.camera, 1), rec)

    def surface_hits(self, view: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The mesh behind every pixel of calibrated view ``view`` (``object/aAAA``): flat
        pixel indices (N,), surface points (N, 3) and normals (N, 3), object frame
        (:func:`reconstruct.rendering.surface_hits`)."""
        return surface_hits(self.scene, self.rays, dict(self.inputs.views)[view])


def render_angle(source: Relightable, angle_deg: float, light: int) -> Rendered:
    """Render ``source`` with the plate at any ``angle_deg`` (the calibrated turntable's
    pose) under the plan's LED ``light``; no captured image to compare with."""
    orbit = source.inputs.orbit
    assert orbit is not None
    if light not in orbit.lights_m or light not in orbit.scales:
        known = sorted(set(orbit.lights_m) & set(orbit.scales))
        raise LumirigError(f"--light: expected one of {known} (LEDs with a calibrated "
                           f"position and scale), found {light}")
    rendering = render(source.scene, source.rays, source.rec, orbit.pose(angle_deg),
                       orbit.light_object_m(light, angle_deg), orbit.scales[light])
    stem = f"angle{angle_deg:07.3f}_l{light:02d}"
    meta = {"angle_deg": angle_deg}
    return _write(source, rendering, stem, meta, light, None)


def render_view(source: Relightable, view: str, light: int) -> Rendered:
    """Render ``source`` for calibrated ``view`` (``object/aAAA``) and the plan's LED index
    ``light``; files go to ``renders/`` in its output directory."""
    inputs = source.inputs
    names = [name for name, _ in inputs.views]
    if view not in names:
        raise LumirigError(f"--view: expected one of {', '.join(names)}, found {view!r}")
    pose = dict(inputs.views)[view]
    image = next((im for im in inputs.images if names[im.view] == view and im.light == light),
                 None)
    lights = sorted({im.light for im in inputs.images})
    if image is None:
        raise LumirigError(f"--light: expected one of {lights} (LEDs with a calibrated "
                           f"position and scale, captured at {view}), found {light}")
    rendering = render(source.scene, source.rays, source.rec, pose, image.light_object_m,
                       image.scale)
    stem = f"{view.replace('/', '_')}_l{light:02d}"
    channels, _ = read_exr(image.path)
    return _write(source, rendering, stem, {"view": view}, light, channels)


def _write(source: Relightable, rendering, stem: str, meta: dict, light: int,
           captured: dict[str, np.ndarray] | None) -> Rendered:
    """EXR and PNG of ``rendering``; beside a ``captured`` image's channels also the RMS and
    the captured | rendered | error panel."""
    out = source.out
    target = out / "renders"
    exr = target / f"{stem}.exr"
    write_exr(exr, {"RGB": rendering.rgb, "known": rendering.known.astype(np.float32)},
              {"software": {"lumirig": __version__}, **meta, "light_index": light,
               "units": "DN/s above black, as the HDR images", "reconstruction": str(out)})
    reference = captured["RGB"] if captured is not None else rendering.rgb
    white = float(np.percentile(reference[rendering.on_object], 99.5)) \
        if rendering.on_object.any() else 1.0
    png = target / f"{stem}.png"
    write_atomic(png, png_bytes(srgb8(rendering.rgb, white)))
    if captured is None:
        return Rendered(exr, png, None, None)
    both = rendering.known & (captured["saturated"] == 0)
    d = (rendering.rgb - reference)[both]
    rms = float(np.sqrt((d**2).mean())) if len(d) else None
    error = np.abs(rendering.rgb - reference).sum(axis=2) * both
    panel = np.concatenate([srgb8(reference, white), srgb8(rendering.rgb, white),
                            srgb8(np.repeat(error[..., None], 3, axis=2),
                                     max(white * 0.25, 1e-30))], axis=1)
    compare = target / f"{stem}_compare.png"
    write_atomic(compare, png_bytes(panel))
    return Rendered(exr, png, compare, rms)
