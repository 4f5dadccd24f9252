"""Lumitexels: surface points with their radiance samples, as a structure of arrays.

A lumitexel (Lensch et al.) is a point on the mesh with its interpolated normal and one
radiance sample per HDR view that sees it lit. Samples are stored ragged, sorted by
lumitexel: lumitexel ``i`` owns samples ``offsets[i]:offsets[i + 1]``. Directions are unit
vectors in the lumitexel's local frame (z the normal, x the tangent of
:func:`tangent_frame`); a sample's ``value`` is ``f_r cos(theta_i)`` in 1/sr (the HDR value
divided by the light's calibrated scale and multiplied by the squared light distance) and
``sigma`` its standard deviation from the HDR merge, same units.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from rig.atomic import commit, temp_path
from rig.errors import LumirigError

FORMAT_VERSION = 1


@dataclass(frozen=True)
class Samples:
    """Radiance samples ready for fitting: cosines ``cos_i`` (S,) to the light, ``cos_o``
    (S,) to the viewer, ``cos_io`` (S,) between the two; ``value`` (S, 3) f_r cos(theta_i)
    in 1/sr; ``sigma`` (S, 3) its standard deviation; ``owner`` (S,) the index of the
    sample's lumitexel within the selection it was gathered for."""

    cos_i: np.ndarray
    cos_o: np.ndarray
    cos_io: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    owner: np.ndarray

    def __len__(self) -> int:
        return len(self.cos_i)

    def take(self, mask: np.ndarray) -> Samples:
        """The samples where ``mask`` (S,) holds (owners keep their numbering)."""
        return Samples(*(getattr(self, f.name)[mask] for f in fields(self)))


@dataclass(frozen=True)
class Lumitexels:
    """All lumitexels of an object (L of them, S samples in all).

    Per lumitexel: ``position`` (L, 3) float64 object frame in metres, ``normal`` (L, 3)
    float32 unit, ``face`` (L,) int32 mesh face, ``bary`` (L, 3) float32 barycentrics in that
    face, ``best_view`` (L,) int16 index into ``views`` of the view it was sampled from,
    ``offsets`` (L + 1,) int64. Per sample: ``light_dir`` and ``view_dir`` (S, 3) float32 in
    the local frame, ``value`` and ``sigma`` (S, 3) float32 in 1/sr, ``view`` (S,) int16 index
    into ``hdr_views`` (the EXR it came from). ``meta`` holds the views, inputs and config.
    """

    position: np.ndarray
    normal: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    best_view: np.ndarray
    offsets: np.ndarray
    light_dir: np.ndarray
    view_dir: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    view: np.ndarray
    meta: dict[str, Any]

    def __len__(self) -> int:
        return len(self.position)

    @property
    def n_samples(self) -> int:
        """S, the number of samples."""
        return int(self.offsets[-1])

    @property
    def counts(self) -> np.ndarray:
        """Samples per lumitexel (L,)."""
        return np.diff(self.offsets)

    def sample_owner(self) -> np.ndarray:
        """The lumitexel (S,) of every sample."""
        return np.repeat(np.arange(len(self), dtype=np.int64), self.counts)

    def samples(self, selection: np.ndarray | None = None) -> Samples:
        """The samples of lumitexels ``selection`` (n,) (all if None), as float64 cosines."""
        from reconstruct.sample_gather import gather_samples  # numba, when samples are asked

        sel = np.arange(len(self)) if selection is None else np.asarray(selection,
                                                                         dtype=np.int64)
        return Samples(*gather_samples(self.light_dir, self.view_dir, self.value, self.sigma,
                                       self.offsets[sel], self.counts[sel]))

    def save(self, path: Path) -> Path:
        """Write ``lumitexels.npz`` (arrays, plus ``meta`` as JSON) atomically."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "meta"}
        arrays["meta_json"] = np.array(json.dumps({"format_version": FORMAT_VERSION,
                                                   **self.meta}))
        save_npz(path, arrays)
        return path

    @classmethod
    def load(cls, path: Path) -> Lumitexels:
        """Read a file written by :meth:`save`; another format version is an error."""
        path = Path(path)
        try:
            with np.load(path) as data:
                meta = json.loads(str(data["meta_json"]))
                if meta.get("format_version") != FORMAT_VERSION:
                    raise LumirigError(f"{path}: format_version: expected {FORMAT_VERSION}, "
                                       f"found {meta.get('format_version')!r}")
                arrays = {f.name: data[f.name] for f in fields(cls) if f.name != "meta"}
        except FileNotFoundError:
            raise LumirigError(f"{path}: no such lumitexel file") from None
        except (OSError, ValueError, KeyError) as exc:
            raise LumirigError(f"{path}: not a lumitexel file ({exc})") from None
        return cls(**arrays, meta=meta)

    @classmethod
    def read_meta(cls, path: Path) -> dict[str, Any]:
        """The ``meta`` of a file written by :meth:`save`, with no array read (a full-scale
        file holds 1.2 GB of samples); errors as :meth:`load`'s."""
        path = Path(path)
        try:
            with np.load(path) as data:
                meta = json.loads(str(data["meta_json"]))
                missing = [f.name for f in fields(cls) if f.name != "meta"
                           and f.name not in data.files]
        except FileNotFoundError:
            raise LumirigError(f"{path}: no such lumitexel file") from None
        except (OSError, ValueError, KeyError) as exc:
            raise LumirigError(f"{path}: not a lumitexel file ({exc})") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise LumirigError(f"{path}: format_version: expected {FORMAT_VERSION}, "
                               f"found {meta.get('format_version')!r}")
        if missing:
            raise LumirigError(f"{path}: not a lumitexel file (no {', '.join(missing)})")
        return meta


def save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write arrays to ``path`` atomically; an interrupted write leaves no temporary file."""
    tmp = temp_path(Path(path)).with_suffix(".npz")
    try:
        np.savez(tmp, **arrays)
        commit(tmp, Path(path))
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def tangent_frame(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A tangent and bitangent (N, 3) for unit normals (N, 3): the tangent is the world x
    axis (y where the normal is near x) made orthogonal to the normal."""
    ref = np.zeros_like(normal)
    near_x = np.abs(normal[:, 0]) > 0.9
    ref[~near_x, 0] = 1.0
    ref[near_x, 1] = 1.0
    t = ref - np.einsum("ij,ij->i", ref, normal)[:, None] * normal
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    return t, np.cross(normal, t)


def local_frames(normal: np.ndarray) -> np.ndarray:
    """The local frames (N, 3, 3) of unit normals (N, 3), rows tangent, bitangent and normal
    (:func:`tangent_frame`): ``frames @ v`` is ``v`` in the local frame."""
    t, b = tangent_frame(normal)
    return np.stack([t, b, normal], axis=1)
