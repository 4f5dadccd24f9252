"""A fake of the python-gphoto2 surface that Gphoto2Camera uses.

This is the one test double in the suite: no camera can be attached to the machines the tests
run on, so libgphoto2 cannot be exercised for real. The fake follows python-gphoto2's calling
conventions (``gp_widget_get_child_by_name`` returns ``(status, widget)``, errors are
``GPhoto2Error`` with a ``code``, ``capture`` returns a ``CameraFilePath``, ``wait_for_event``
returns ``(type, data)``) and can be scripted to fail like a camera in the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field

GP_OK = 0
GP_ERROR_BAD_PARAMETERS = -2
GP_CAPTURE_IMAGE = 0
GP_FILE_TYPE_NORMAL = 1
GP_EVENT_UNKNOWN, GP_EVENT_TIMEOUT, GP_EVENT_FILE_ADDED = 0, 1, 2


CR3_HEAD = b"\x00\x00\x00\x18ftypcrx "
JPEG_HEAD = b"\xff\xd8\xff\xe0"


def raw_bytes(n: int, shutter: str) -> bytes:
    """What the fake's raw file of shot ``n`` at ``shutter`` holds: a CR3 header and a label."""
    return CR3_HEAD + f"raw {n} at {shutter}".encode()


class GPhoto2Error(Exception):
    def __init__(self, code: int) -> None:
        super().__init__(f"[{code}] fake gphoto2 error")
        self.code = code


@dataclass
class Widget:
    name: str
    value: str
    choices: list[str] = field(default_factory=list)

    def get_value(self) -> str:
        return self.value

    def set_value(self, value: str) -> None:
        if self.choices and value not in self.choices:
            raise GPhoto2Error(GP_ERROR_BAD_PARAMETERS)
        self.value = value

    def get_choices(self) -> list[str]:
        return list(self.choices)


@dataclass
class CameraFilePath:
    folder: str
    name: str


class CameraFile:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def save(self, path: str) -> None:
        with open(path, "wb") as fh:
            fh.write(self.data)


class FakeBody:
    """The camera's state, shared by every Camera object (re-initialisation keeps it)."""

    def __init__(self) -> None:
        self.settings = {
            "cameramodel": Widget("cameramodel", "Canon EOS 90D"),
            "serialnumber": Widget("serialnumber", "0123456789"),
            "iso": Widget("iso", "100", ["Auto", "100", "200", "400", "800"]),
            "aperture": Widget("aperture", "5.6", ["4", "5.6", "8", "11"]),
            "imageformat": Widget("imageformat", "Large Fine JPEG",
                                  ["Large Fine JPEG", "RAW", "RAW + Large Fine JPEG"]),
            "capturetarget": Widget("capturetarget", "Memory card",
                                    ["Internal RAM", "Memory card"]),
            "shutterspeed": Widget("shutterspeed", "1/60",
                                   ["bulb", "2", "1", "0.5", "1/4", "1/8", "1/15", "1/30",
                                    "1/60", "1/125", "1/250", "1/500", "1/1000"]),
        }
        self.jpeg_only = {"Large Fine JPEG", "JPEG Fine"}
        self.card: dict[str, bytes] = {}
        self.events: list[tuple[int, object]] = []
        self.fail: dict[str, list[int]] = {}
        self.shots = 0
        self.inits = 0
        self.calls: list[str] = []

    def image_format(self) -> str:
        """The body's image format, under the name its family gives the widget."""
        widget = self.settings.get("imageformat") or self.settings["imagequality"]
        return widget.value

    def as_nikon(self) -> FakeBody:
        """Rename the widgets and choices as libgphoto2 shows a Nikon DSLR."""
        self.settings["cameramodel"].value = "Nikon D750"
        del self.settings["aperture"], self.settings["imageformat"]
        self.settings["f-number"] = Widget("f-number", "f/5.6", ["f/4", "f/5.6", "f/8", "f/11"])
        self.settings["imagequality"] = Widget("imagequality", "JPEG Fine",
                                               ["JPEG Basic", "JPEG Fine", "NEF (Raw)",
                                                "NEF+Fine"])
        self.settings["iso"] = Widget("iso", "100", ["100", "200", "400"])
        return self

    def maybe_fail(self, name: str) -> None:
        self.calls.append(name)
        queue = self.fail.get(name)
        if queue:
            raise GPhoto2Error(queue.pop(0))


BODY = FakeBody()


class Config:
    def __init__(self, body: FakeBody) -> None:
        self.children = {k: Widget(w.name, w.value, list(w.choices))
                         for k, w in body.settings.items()}


def gp_widget_get_child_by_name(config: Config, name: str):
    widget = config.children.get(name)
    return (GP_OK, widget) if widget is not None else (GP_ERROR_BAD_PARAMETERS, None)


class Camera:
    def __init__(self) -> None:
        self.body = BODY
        self.port: PortInfo | None = None

    def set_port_info(self, port: PortInfo) -> None:
        self.port = port

    def init(self) -> None:
        self.body.maybe_fail("init")
        self.body.inits += 1

    def exit(self) -> None:
        pass

    def get_config(self) -> Config:
        self.body.maybe_fail("get_config")
        return Config(self.body)

    def set_config(self, config: Config) -> None:
        self.body.maybe_fail("set_config")
        for k, w in config.children.items():
            self.body.settings[k].value = w.value

    def capture(self, kind: int) -> CameraFilePath:
        self.body.maybe_fail("capture")
        self.body.shots += 1
        n = self.body.shots
        raw = f"IMG_{n:04d}.CR3"
        shutter = self.body.settings["shutterspeed"].value
        fmt = self.body.image_format()
        jpg = f"IMG_{n:04d}.JPG"
        if fmt in self.body.jpeg_only:
            self.body.card[jpg] = JPEG_HEAD + f"jpeg {n} at {shutter}".encode()
            return CameraFilePath("/store", jpg)
        self.body.card[raw] = raw_bytes(n, shutter)
        if "JPEG" in fmt or "Fine" in fmt:
            self.body.card[jpg] = JPEG_HEAD + b"jpeg"
            self.body.events.append((GP_EVENT_FILE_ADDED, CameraFilePath("/store", jpg)))
        return CameraFilePath("/store", raw)

    def file_get(self, folder: str, name: str, kind: int) -> CameraFile:
        self.body.maybe_fail("file_get")
        return CameraFile(self.body.card[name])

    def file_delete(self, folder: str, name: str) -> None:
        self.body.maybe_fail("file_delete")
        del self.body.card[name]

    def wait_for_event(self, timeout_ms: int):
        self.body.maybe_fail("wait_for_event")
        if self.body.events:
            return self.body.events.pop(0)
        return GP_EVENT_TIMEOUT, None


class PortInfo:
    def __init__(self, path: str) -> None:
        self.path = path

    def get_path(self) -> str:
        return self.path


class PortInfoList:
    """libgphoto2's port list: generic entries; a specific address under one of them is
    added on lookup, anything else is -5 (unknown port)."""

    def __init__(self) -> None:
        self.ports = [PortInfo("usb:"), PortInfo("serial:")]

    def load(self) -> None:
        pass

    def __len__(self) -> int:
        return len(self.ports)

    def __getitem__(self, index: int) -> PortInfo:
        return self.ports[index]

    def lookup_path(self, path: str) -> int:
        if not any(path.startswith(p.path) for p in self.ports):
            raise GPhoto2Error(-5)
        self.ports.append(PortInfo(path))
        return len(self.ports) - 1


def reset() -> FakeBody:
    """A fresh camera body for a test."""
    global BODY
    BODY = FakeBody()
    return BODY
