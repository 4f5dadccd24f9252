"""OpenEXR files: float channels, lossless RLE compression, lumirig metadata as JSON."""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

import numpy as np

from rig.atomic import commit, removing_on_failure, temp_path
from rig.cores import cores
from rig.errors import LumirigError

METADATA_KEY = "lumirig"
# Scanlines per chunk by compression (OpenEXR's enum: NONE, RLE, ZIPS, ZIP, PIZ, PXR24, B44,
# B44A, DWAA, DWAB).
LINES_PER_CHUNK = {0: 1, 1: 1, 2: 1, 3: 16, 4: 32, 5: 16, 6: 32, 7: 32, 8: 32, 9: 256}
MAGIC = 20000630


def write_exr(path: Path, channels: dict[str, np.ndarray], metadata: dict[str, Any],
              compression: str = "RLE") -> None:
    """Write float32 channels atomically; ``metadata`` goes into the header as JSON.

    ``channels`` maps names to (H, W) or (H, W, 3) arrays (an RGB array under the name
    "RGB" is stored as channels R, G, B). Arrays are made contiguous first: OpenEXR writes
    strided views scrambled. ``compression`` is one of OpenEXR's lossless ones, "RLE"
    (the default), "ZIP" or "NONE": on a 2048x1536 merged view RLE writes in a third of ZIP's
    time and reads faster, for files 1.3x larger (decision 0034).
    """
    import OpenEXR

    kinds = {"RLE": OpenEXR.RLE_COMPRESSION, "ZIP": OpenEXR.ZIP_COMPRESSION,
             "NONE": OpenEXR.NO_COMPRESSION}
    if compression not in kinds:
        raise ValueError(f"EXR compression: expected one of {', '.join(kinds)}, "
                         f"found {compression!r}")
    header = {
        "compression": kinds[compression],
        "type": OpenEXR.scanlineimage,
        METADATA_KEY: json.dumps(metadata, sort_keys=True),
    }
    data = {name: np.ascontiguousarray(a, dtype=np.float32) for name, a in channels.items()}
    _pool(cores())
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_path(path).with_suffix(".exr")
    with removing_on_failure(tmp, path):
        OpenEXR.File(header, data).write(str(tmp))
        commit(tmp, path)


def _pool(threads: int) -> None:
    """Size OpenEXR's process-wide pool of threads that compress and decompress blocks."""
    import OpenEXR

    if OpenEXR.global_thread_count() != threads:
        OpenEXR.set_global_thread_count(threads)


def exr_intact(path: Path) -> bool:
    """Whether a single-part scanline EXR file holds every chunk its header and offset table
    promise (the header, the offset table and one chunk's leader are read, nothing decoded):
    False for a file cut short or with an offset table pointing past its end. Files of other
    kinds (tiled, deep, multi-part, an unknown compression) are not judged: True."""
    try:
        with open(path, "rb") as f:
            if f.read(4) != struct.pack("<i", MAGIC):
                return False
            size = f.seek(0, 2)
            read = 1 << 16
            while True:  # a header longer than what was read is read again, longer
                f.seek(0)
                data = f.read(read)
                try:
                    version, attrs, pos = _header(data)
                    break
                except (ValueError, KeyError, IndexError, struct.error):
                    if read >= size:
                        return False
                    read *= 8
            if version & 0x1A00:  # tiled, deep or multi-part
                return True
            lines = LINES_PER_CHUNK.get(attrs["compression"][0])
            if lines is None:
                return True
            _, y0, _, y1 = struct.unpack("<iiii", attrs["dataWindow"])
            chunks = -(-(y1 - y0 + 1) // lines)
            f.seek(pos)
            table = f.read(8 * chunks)
            if len(table) < 8 * chunks:
                return False
            offsets = np.frombuffer(table, dtype="<u8")
            if offsets.min() < pos + 8 * chunks or offsets.max() + 8 > size:
                return False
            f.seek(int(offsets.max()))
            _, length = struct.unpack("<ii", f.read(8))
            return int(offsets.max()) + 8 + length <= size
    except (OSError, ValueError, KeyError, IndexError, struct.error):
        return False


def _header(data: bytes) -> tuple[int, dict[str, bytes], int]:
    """The version field, the attributes (name -> raw value) and the offset table's position
    of an EXR header held whole in ``data``; raises where ``data`` ends too soon or is no
    EXR header (a wrong magic number is a ValueError)."""
    magic, version = struct.unpack_from("<ii", data, 0)
    if magic != MAGIC:
        raise ValueError("not an EXR file")
    pos, attrs = 8, {}
    while True:
        end = data.index(b"\0", pos)
        name = data[pos:end].decode("latin-1")
        if not name:
            return version, attrs, end + 1
        type_end = data.index(b"\0", end + 1)
        (length,) = struct.unpack_from("<i", data, type_end + 1)
        value_at = type_end + 5
        if length < 0 or value_at + length > len(data):
            raise IndexError("attribute past the end of what was read")
        attrs[name] = data[value_at:value_at + length]
        pos = value_at + length


def _damaged(path: Path, why: object) -> LumirigError:
    return LumirigError(f"{path}: a damaged or truncated EXR image ({why}); if it is a merged "
                        "view, `lumirig hdr DIR` merges it again")


def _check_intact(path: Path) -> None:
    """Refuse a file cut short before OpenEXR reads it (it would print its own complaints)."""
    if not exr_intact(path):
        raise _damaged(path, "its chunks do not all lie in the file")


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Channels (name -> array; R, G, B come back together as "RGB") and lumirig metadata."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise LumirigError(f"{path}: no such EXR file")
    _check_intact(path)
    _pool(cores())
    try:
        with OpenEXR.File(str(path)) as f:
            meta = f.header().get(METADATA_KEY)
            channels = {name: np.array(ch.pixels) for name, ch in f.channels().items()}
    except (OSError, ValueError, RuntimeError) as exc:
        raise _damaged(path, exc) from None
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
    _check_intact(path)
    _pool(threads)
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
        try:
            data = f.channels(wanted, Imath.PixelType(Imath.PixelType.FLOAT),
                              box.min.y + first, box.min.y + last)
        except (OSError, ValueError, RuntimeError) as exc:
            raise _damaged(path, exc) from None
        meta = header.get(METADATA_KEY)
    finally:
        f.close()
    planes = {c: np.frombuffer(d, dtype=np.float32).reshape(last - first + 1, width)
              for c, d in zip(wanted, data, strict=True)}
    out = {n: np.stack([planes[c] for c in "RGB"], axis=-1) if n == "RGB" else planes[n]
           for n in names}
    return out, json.loads(meta) if isinstance(meta, bytes) else {}
