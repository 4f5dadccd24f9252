"""OpenEXR files: float channels, lossless ZIP compression, lumirig metadata as JSON."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from rig.atomic import commit, removing_on_failure, temp_path
from rig.errors import LumirigError

METADATA_KEY = "lumirig"


def write_exr(path: Path, channels: dict[str, np.ndarray], metadata: dict[str, Any]) -> None:
    """Write float32 channels atomically; ``metadata`` goes into the header as JSON.

    ``channels`` maps names to (H, W) or (H, W, 3) arrays (an RGB array under the name
    "RGB" is stored as channels R, G, B). Arrays are made contiguous first: OpenEXR writes
    strided views scrambled.
    """
    import OpenEXR

    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        METADATA_KEY: json.dumps(metadata, sort_keys=True),
    }
    data = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in channels.items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path).with_suffix(".exr")
    with removing_on_failure(tmp, path):
        OpenEXR.File(header, data).write(str(tmp))
        commit(tmp, path)


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Channels (name -> array; R, G, B come back together as "RGB") and lumirig metadata."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such EXR file")
    with OpenEXR.File(str(path)) as f:
        meta = f.header().get(METADATA_KEY)
        channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    return channels, json.loads(meta) if isinstance(meta, str) else {}


def read_exr_meta(path: Path) -> dict[str, Any]:
    """The lumirig metadata of an EXR file, from its header alone (no pixel is decoded:
    a 2048x1536 merged view's header reads in a small fraction of its pixels' time)."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such EXR file")
    with OpenEXR.File(str(path), header_only=True) as f:
        meta = f.header().get(METADATA_KEY)
    return json.loads(meta) if isinstance(meta, str) else {}


def read_exr_rows(path: Path, names: list[str], first: int, last: int,
                  threads: int = 1) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Channels ``names`` of the rows ``first`` to ``last`` (inclusive, image rows counted
    from the data window's top) as (last - first + 1, W) float32 arrays ("RGB" reads R, G, B
    as one (rows, W, 3) array), and the lumirig metadata.

    Only the compressed blocks holding those rows are read and decoded, ``threads`` at a
    time (OpenEXR's process-wide pool): what a reconstruction needs of an image is the few
    hundred rows around the object, in five of its six channels.
    """
    import Imath
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such EXR file")
    if OpenEXR.global_thread_count() != threads:
        OpenEXR.set_global_thread_count(threads)
    wanted = [c for n in names for c in (("R", "G", "B") if n == "RGB" else (n,))]
    f = OpenEXR.InputFile(str(path))
    try:
        header = f.header()
        missing = sorted(set(wanted) - set(header["channels"]))
        if missing:
            raise LumirigError(f"{path}: no channel {', '.join(missing)} (the file has "
                               f"{', '.join(sorted(header['channels']))})")
        box = header["dataWindow"]
        width, height = box.max.x - box.min.x + 1, box.max.y - box.min.y + 1
        if not 0 <= first <= last < height:
            raise LumirigError(f"{path}: rows {first} to {last} asked for, the image has rows "
                               f"0 to {height - 1}")
        data = f.channels(wanted, Imath.PixelType(Imath.PixelType.FLOAT),
                          box.min.y + first, box.min.y + last)
        meta = header.get(METADATA_KEY)
    finally:
        f.close()
    planes = {c: np.frombuffer(d, dtype=np.float32).reshape(last - first + 1, width)
              for c, d in zip(wanted, data, strict=True)}
    out = {n: np.stack([planes[c] for c in "RGB"], axis=-1) if n == "RGB" else planes[n]
           for n in names}
    return out, json.loads(meta) if isinstance(meta, bytes) else {}
