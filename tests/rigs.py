"""Simulated rig configs for device tests, with ports under a temporary folder."""

from __future__ import annotations

from pathlib import Path

from rig.configfile import validate
from rig.rig_config import RigConfig
from tests.conftest import CONFIGS


def sim_rig(tmp: Path, time_scale: float = 50.0, **turntable) -> RigConfig:
    data = {
        "name": "test rig",
        "turntable": {"port": str(tmp / "turntable"), "timeout_s": 0.3,
                      "connect_timeout_s": 1.0, "settle_s": 0.0, "reconnect_delay_s": 0.05,
                      "feed_deg_min": 7200.0, **turntable},
        "light": {"port": str(tmp / "light"), "identity": "LED8-SIM", "timeout_s": 0.3,
                  "connect_timeout_s": 1.0, "settle_s": 0.0, "reconnect_delay_s": 0.05,
                  "channels": [{"index": i, "name": f"led{i}", "max_current_a": 1.0}
                               for i in range(1, 9)]},
        "camera": {"backend": "simulated"},
        "simulation": {"scene": str(CONFIGS / "scene" / "default.toml"),
                       "time_scale": time_scale},
    }
    return validate(RigConfig, data, "test rig")
