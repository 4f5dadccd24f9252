"""The capture directory: config snapshot, journal of completed shots, raw files, brackets.

Layout (``docs/formats.md`` has the full description)::

    DIR/capture.json                      resolved configs, software version, format version
    DIR/journal.jsonl                     one JSON line per completed shot
    DIR/raw/<part>/a<AAA>_l<LL>_e<EE>.dng raw files (angle, light, exposure index)
    DIR/log/                              session logs
"""

from __future__ import annotations

import json
import uuid
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rig import __version__
from rig.atomic import adopt_atomic, sha256_file, temp_path, write_atomic
from rig.configfile import M, validate
from rig.errors import CaptureDirError
from rig.journal import JournalWriter, scan

FORMAT_VERSION = 1
CAPTURE_FILE = "capture.json"
JOURNAL_FILE = "journal.jsonl"
PARTS = ("sensor", "intrinsics", "empty", "lights", "object")


@dataclass(frozen=True, order=True)
class ShotKey:
    """Identity of one shot: plan part, angle (or board pose) index, light index, exposure index."""

    part: str
    angle: int
    light: int
    exposure: int

    def __post_init__(self) -> None:
        if self.part not in PARTS:
            raise ValueError(f"part must be one of {PARTS}, got {self.part!r}")
        for name in ("angle", "light", "exposure"):
            value = getattr(self, name)
            if not 0 <= value < 1000:
                raise ValueError(f"{name} index must be in [0, 1000), got {value}")

    @property
    def view(self) -> ViewKey:
        """The (part, angle, light) view this shot belongs to."""
        return ViewKey(self.part, self.angle, self.light)

    def relpath(self, suffix: str = ".dng") -> str:
        """File path of the shot relative to the capture directory."""
        return f"raw/{self.part}/a{self.angle:03d}_l{self.light:02d}_e{self.exposure:02d}{suffix}"


@dataclass(frozen=True, order=True)
class ViewKey:
    """Identity of one view: the shots of one bracket share it."""

    part: str
    angle: int
    light: int


@dataclass(frozen=True)
class ShotRecord:
    """A completed shot as journaled: its file, hash and the device states read back.

    ``exposure_s`` is the exposure the camera reports having used, ``angle_deg`` the turntable
    position the firmware reported, ``led_current_a`` the current read back per lit channel,
    ``attempt`` 0 for the first take and n for the n-th retake of a damaged file,
    ``bracket_s`` the nominal exposures metering chose for the view (None: the plan's),
    ``plate_zero`` what the turntable's zero (MPos 0) was: ``"homed"`` (the homing switch) or
    ``"power-up"`` (homing off: where the plate stood when the firmware started).
    """

    key: ShotKey
    file: str
    sha256: str
    size_bytes: int
    exposure_s: float
    exposure_nominal_s: float
    angle_deg: float
    led_current_a: dict[str, float]
    t_start: str
    t_end: str
    camera: dict[str, Any] = field(default_factory=dict)
    attempt: int = 0
    bracket_s: list[float] | None = None
    plate_zero: str | None = None

    def to_entry(self) -> dict[str, Any]:
        """The journal entry (a JSON object) for this record."""
        entry = asdict(self)
        entry["format_version"] = FORMAT_VERSION
        return entry

    @classmethod
    def from_entry(cls, entry: dict[str, Any]) -> ShotRecord:
        """Rebuild a record from a journal entry."""
        data = {k: v for k, v in entry.items() if k not in ("format_version", "session")}
        data["key"] = ShotKey(**data["key"])
        return cls(**data)


def _entry_key(entry: dict[str, Any]) -> tuple[ShotKey, int]:
    return ShotKey(**entry["key"]), int(entry.get("attempt", 0))


def differences(a: Any, b: Any, prefix: str = "") -> list[str]:
    """Key paths (``rig.camera.iso``, ``plan.turntable.count``) where two JSON values differ."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            path = f"{prefix}.{key}" if prefix else str(key)
            if key not in a or key not in b:
                out.append(path)
            else:
                out += differences(a[key], b[key], path)
        return out
    return [] if a == b else [prefix or "(the whole config)"]


def now_iso() -> str:
    """Current UTC time, ISO 8601 with microseconds."""
    return datetime.now(UTC).isoformat(timespec="microseconds")


class CaptureDir:
    """Reader and writer of one capture directory."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)
        self._writer: JournalWriter | None = None
        self.rebound: list[str] = []  # config keys changed when an empty session was rebound
        self._session: str | bool | None = False

    @property
    def journal_path(self) -> Path:
        """The journal file."""
        return self.root / JOURNAL_FILE

    @classmethod
    def create(cls, root: Path | str, configs: dict[str, Any]) -> CaptureDir:
        """Start a new capture directory holding the resolved ``configs`` (name -> dict).

        An existing directory with the same configs is reopened; one with different configs
        is refused, so nothing captured under other settings gets mixed in, unless nothing was
        captured at all (no journaled shot, no raw file: a start that failed before its first
        shot): that session is bound to the new configs, and :attr:`rebound` names what
        changed.
        """
        root = Path(root)
        snapshot = {
            "format_version": FORMAT_VERSION,
            "software": {"lumirig": __version__},
            "created": now_iso(),
            "session": uuid.uuid4().hex,
            "configs": configs,
        }
        how, changed = cls.binding(root, configs)
        if how == "resume":
            return cls(root)
        root.mkdir(parents=True, exist_ok=True)
        write_atomic(root / CAPTURE_FILE,
                     json.dumps(snapshot, indent=2, sort_keys=True).encode() + b"\n")
        fresh = cls(root)
        fresh.rebound = changed
        return fresh

    @classmethod
    def binding(cls, root: Path | str, configs: dict[str, Any]) -> tuple[str, list[str]]:
        """What :meth:`create` would do with ``root``, without writing: ``("new", [])``,
        ``("resume", [])`` or ``("rebind", changed keys)``; a directory it would refuse
        raises :class:`CaptureDirError` with the reason."""
        root = Path(root)
        path = root / CAPTURE_FILE
        if not path.exists() and ((root / JOURNAL_FILE).exists() or (root / "raw").exists()):
            raise CaptureDirError(f"{root}: has a journal or raw files but no {CAPTURE_FILE}: "
                                  "not a lumirig session, or damaged; use a new --out directory")
        if not path.exists():
            return "new", []
        found = cls.open(root).metadata()
        wanted = json.loads(json.dumps(configs))
        if found["configs"] == wanted:
            return "resume", []
        changed = differences(found["configs"], wanted)
        if not cls(root).shots() and not any(p.is_file() for p in (root / "raw").rglob("*")):
            return "rebind", changed
        shown = ", ".join(changed[:6]) + (f" and {len(changed) - 6} more"
                                          if len(changed) > 6 else "")
        raise CaptureDirError(
            f"{path}: the capture was started with other settings ({shown} differ); "
            "use a new --out directory or the original configs"
        )

    @classmethod
    def open(cls, root: Path | str) -> CaptureDir:
        """Open an existing capture directory for reading (or resuming)."""
        root = Path(root)
        if not (root / CAPTURE_FILE).is_file():
            raise CaptureDirError(f"{root}: not a capture directory (no {CAPTURE_FILE})")
        return cls(root)

    def metadata(self) -> dict[str, Any]:
        """The contents of ``capture.json``."""
        path = self.root / CAPTURE_FILE
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as exc:
            raise CaptureDirError(f"{path}: not valid JSON: {exc}") from None
        if not isinstance(data, dict):
            raise CaptureDirError(f"{path}: holds a JSON {type(data).__name__}, expected the "
                                  "object lumirig writes (format_version, configs, ...)")
        version = data.get("format_version")
        if version != FORMAT_VERSION:
            raise CaptureDirError(
                f"{path}: format_version {version!r} is not supported (expected {FORMAT_VERSION})"
            )
        return data

    def config(self, name: str, model: type[M]) -> M:
        """The resolved ``name`` config (``rig``, ``plan``) the capture was taken with,
        validated as ``model``; a missing or hand-broken one names the file and key."""
        path = self.root / CAPTURE_FILE
        configs = self.metadata().get("configs")
        if not isinstance(configs, dict) or not isinstance(configs.get(name), dict):
            raise CaptureDirError(f"{path}: configs.{name}: missing or not a table; the file "
                                  "is damaged or was not written by lumirig capture")
        return validate(model, configs[name], f"{path}: configs.{name}")

    @property
    def session(self) -> str | None:
        """The session id ``capture.json`` was created with (None: a ``capture.json`` from
        before sessions were recorded); every journal line carries it."""
        if self._session is False:
            path = self.root / CAPTURE_FILE
            self._session = self.metadata().get("session") if path.is_file() else None
        return self._session

    def shots(self) -> dict[ShotKey, ShotRecord]:
        """Every journaled shot in journal order; a retaken shot by its latest take. A line
        of another session (a journal copied or left under this ``capture.json``) is an
        error naming both."""
        found = scan(self.journal_path, _entry_key)
        latest: dict[ShotKey, ShotRecord] = {}
        ours = self.session
        for entry in found.entries:
            theirs = entry.get("session")
            if ours is not None and theirs != ours:
                raise CaptureDirError(
                    f"{self.journal_path}: the shot {ShotKey(**entry['key'])} was journaled by "
                    f"session {theirs!r}, not by this capture's {ours!r} ({CAPTURE_FILE}): the "
                    "journal and raw files belong to another capture. Move them back to their "
                    "own capture directory, or use a new --out directory")
            record = ShotRecord.from_entry(entry)
            if record.key not in latest or record.attempt > latest[record.key].attempt:
                latest[record.key] = record
        return latest

    def brackets(self) -> dict[ViewKey, list[ShotRecord]]:
        """Journaled shots grouped per view, each bracket sorted by exposure index."""
        groups: dict[ViewKey, list[ShotRecord]] = defaultdict(list)
        for key, record in sorted(self.shots().items()):
            groups[key.view].append(record)
        return dict(groups)

    def verify(self, records: list[ShotRecord] | None = None) -> list[str]:
        """Check files against their journaled size and hash; returns one problem per line."""
        return [problem for _, problem in self.damaged(records)]

    def damaged(
        self, records: list[ShotRecord] | None = None
    ) -> list[tuple[ShotRecord, str]]:
        """Journaled shots whose file is missing or differs from the journal, with why."""
        out = []
        for record in records if records is not None else list(self.shots().values()):
            path = self.root / record.file
            if not path.is_file():
                out.append((record, f"{path}: missing (journaled for {record.key})"))
            elif path.stat().st_size != record.size_bytes:
                out.append((record, f"{path}: size {path.stat().st_size} bytes, journal says "
                                    f"{record.size_bytes}"))
            elif sha256_file(path) != record.sha256:
                out.append((record, f"{path}: content hash differs from the journal"))
        return out

    def staging_path(self, key: ShotKey, suffix: str = ".dng") -> Path:
        """Where a driver writes a shot's file before it is adopted by :meth:`store`."""
        final = self.root / key.relpath(suffix)
        final.parent.mkdir(parents=True, exist_ok=True)
        return temp_path(final)

    def store(
        self, key: ShotKey, staged: Path, suffix: str = ".dng", retake: bool = False
    ) -> tuple[str, str, int]:
        """Move a staged file into place atomically; returns (relative path, sha256, size).

        A file already journaled under ``key`` is replaced only for a ``retake`` of a shot
        whose file was found damaged.
        """
        if not retake and (key, 0) in self._journal():
            raise CaptureDirError(f"{self.root}: {key} is already journaled; not overwriting it")
        rel = key.relpath(suffix)
        final = self.root / rel
        digest = adopt_atomic(staged, final)
        return rel, digest, final.stat().st_size

    def record(self, record: ShotRecord) -> None:
        """Journal a completed shot durably (after its file is stored), under this session."""
        entry = record.to_entry()
        if self.session is not None:
            entry["session"] = self.session
        self._journal().append(entry)

    def _journal(self) -> JournalWriter:
        if self._writer is None:
            self._writer = JournalWriter(self.journal_path, _entry_key)
        return self._writer

    def close(self) -> None:
        """Close the journal."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None
