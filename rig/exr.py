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
