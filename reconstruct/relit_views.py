"""``lumirig render``: a reconstruction rendered under a calibrated view and LED, written as
EXR (HDR units) and tone-mapped PNG, beside the captured image where there is one."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from reconstruct.inputs import load_inputs
from reconstruct.lumitexels import Lumitexels
from reconstruct.picture import png_bytes, srgb8
from reconstruct.reconstruction import BASES, LUMITEXELS, PROJECTION, load_mesh
from reconstruct.rendering import Reconstruction, render
from rig import __version__
from rig.atomic import write_atomic
from rig.errors import LumirigError
from rig.exr import read_exr, write_exr


@dataclass(frozen=True)
class Rendered:
    """The files written, and the RMS against the captured image (DN/s) where there is one
    (pixels known in both, unsaturated)."""

    exr: Path
    png: Path
    compare: Path | None
    rms_vs_captured: float | None


def render_view(out: Path, view: str, light: int) -> Rendered:
    """Render the reconstruction in ``out`` for calibrated ``view`` (``object/aAAA``) and
    the plan's LED index ``light``; files go to ``out/renders/``."""

    out = Path(out)
    meta = Lumitexels.load(out / LUMITEXELS).meta
    capture = Path(meta["capture"])
    inputs = load_inputs(capture, Path(meta["stamp"]["inputs"]["calibration"]))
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
    projection = np.load(out / PROJECTION)
    rec = Reconstruction(np.load(out / LUMITEXELS)["position"], projection["labels"],
                         projection["weights"],
                         np.array(json.loads((out / BASES).read_text())["bases"]))
    rendering = render(load_mesh(Path(meta["mesh"])), rec, inputs.camera, pose,
                       image.light_object_m, image.scale, inputs.occluders)
    stem = f"{view.replace('/', '_')}_l{light:02d}"
    target = out / "renders"
    exr = target / f"{stem}.exr"
    write_exr(exr, {"RGB": rendering.rgb, "known": rendering.known.astype(np.float32)},
              {"software": {"lumirig": __version__}, "view": view, "light_index": light,
               "units": "DN/s above black, as the HDR images", "reconstruction": str(out)})
    channels, _ = read_exr(image.path)
    captured = channels["RGB"]
    white = float(np.percentile(captured[rendering.on_object], 99.5)) \
        if rendering.on_object.any() else 1.0
    png = target / f"{stem}.png"
    write_atomic(png, png_bytes(srgb8(rendering.rgb, white)))
    both = rendering.known & (channels["saturated"] == 0)
    d = (rendering.rgb - captured)[both]
    rms = float(np.sqrt((d**2).mean())) if len(d) else None
    error = np.abs(rendering.rgb - captured).sum(axis=2) * both
    panel = np.concatenate([srgb8(captured, white), srgb8(rendering.rgb, white),
                            srgb8(np.repeat(error[..., None], 3, axis=2),
                                     max(white * 0.25, 1e-30))], axis=1)
    compare = target / f"{stem}_compare.png"
    write_atomic(compare, png_bytes(panel))
    return Rendered(exr, png, compare, rms)
