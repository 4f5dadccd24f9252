"""Headless Chromium (Debian's ``chromium``) on a local page: the DOM after load, the console
messages and a screenshot."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image


@dataclass
class Loaded:
    """What Chromium made of a page: its DOM after load, its log (console messages and load
    failures) and a screenshot (H, W, 3) uint8."""

    dom: str
    log: str
    screenshot: np.ndarray


def chromium() -> str | None:
    """The Chromium executable, if installed."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def load(page: Path, shot: Path, size: tuple[int, int] = (1400, 4000)) -> Loaded:
    """Open ``page`` in headless Chromium (no network: the page must be self-contained)."""
    exe = chromium()
    assert exe is not None, "chromium is not installed (make system-deps installs it)"
    common = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
              "--no-first-run", "--enable-logging=stderr", "--v=0",
              "--proxy-server=127.0.0.1:9", f"--window-size={size[0]},{size[1]}"]
    dom = subprocess.run([*common, "--dump-dom", page.resolve().as_uri()], capture_output=True,
                         text=True, timeout=120, check=True)
    snap = subprocess.run([*common, f"--screenshot={shot}", page.resolve().as_uri()],
                          capture_output=True, text=True, timeout=120, check=True)
    return Loaded(dom.stdout, dom.stderr + snap.stderr, np.asarray(Image.open(shot).convert("RGB")))


def colourful(image: np.ndarray) -> float:
    """Share of pixels with a clearly saturated colour (pictures, not text on white)."""
    rgb = image.astype(np.float64)
    return float(((rgb.max(axis=2) - rgb.min(axis=2)) > 40).mean())
