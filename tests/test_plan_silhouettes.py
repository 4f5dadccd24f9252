"""Silhouette angles in a capture plan: the empty and object parts shoot them under their own
LEDs and bracket beside the turntable angles, named so that each object view has its empty
view, and in order of angle; the lights part keeps the turntable's angles."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import pytest

from rig.configfile import load_config
from rig.estimate import DOWNLOAD_S, estimate
from rig.plan import plan_shots, plan_views
from rig.plan_config import PlanConfig
from rig.rig_config import RigConfig
from tests.conftest import CONFIGS

PLAN = """kind = "plan"
name = "sil"
parts = ["empty", "lights", "object"]
[turntable]
count = 4
[lights]
channels = [1, 3, 5, 7]
current_a = 0.5
[bracket]
exposures_s = [0.002, 0.008]
[silhouettes]
count = 12
channels = [5, 1]
exposures_s = [0.004]
"""


def _plan(tmp_path: Path, text: str = PLAN) -> PlanConfig:
    path = tmp_path / "plan.toml"
    path.write_text(text)
    return load_config(path, PlanConfig)


def test_the_empty_and_object_parts_shoot_the_silhouette_angles_under_their_own_leds(
        tmp_path: Path) -> None:
    plan = _plan(tmp_path)
    shots = plan_shots(plan)
    # 12 silhouette angles every 30 deg hold the turntable's 0, 90, 180 and 270: 8 are new.
    assert plan.angles_deg() == [0.0, 90.0, 180.0, 270.0, 30.0, 60.0, 120.0, 150.0, 210.0,
                                 240.0, 300.0, 330.0]
    views: dict[str, dict[int, set]] = defaultdict(lambda: defaultdict(set))
    for s in shots:
        assert s.angle_deg == plan.angles_deg()[s.key.angle]
        assert s.channels == (plan.lights.channels[s.key.light],)
        views[s.key.part][s.key.angle].add((s.key.light, s.exposure_s))
    assert sorted(views["lights"]) == [0, 1, 2, 3]
    for part in ("empty", "object"):
        assert sorted(views[part]) == list(range(12))
        for a in range(4):  # the full views: every LED, the whole bracket
            assert views[part][a] == {(li, t) for li in range(4) for t in (0.002, 0.008)}
        for a in range(4, 12):  # the outline's: LEDs 5 and 1, its own bracket
            assert views[part][a] == {(2, 0.004), (0, 0.004)}
        angles = [s.angle_deg for s in shots if s.key.part == part]
        assert angles == sorted(angles)  # one pass round the plate
    keys = [s.key for s in shots]
    assert len(keys) == len(set(keys))
    assert len(shots) == 2 * (4 * 4 * 2 + 8 * 2) + 4 * 4 * 2


def test_metered_views_and_the_estimate_visit_the_silhouette_angles(tmp_path: Path) -> None:
    plan = _plan(tmp_path)
    metered = {(v.part, v.angle_index, v.light_index) for v in plan_views(plan)}
    planned = {(s.key.part, s.key.angle, s.key.light) for s in plan_shots(plan)}
    assert metered == planned
    rig = load_config(CONFIGS / "rig" / "sim.toml", RigConfig)
    plain = _plan(tmp_path, PLAN.split("[silhouettes]")[0])
    with_sil = estimate(rig, plan, len(plan_shots(plan)))
    without = estimate(rig, plain, len(plan_shots(plain)))
    # Two parts go round in 30-degree steps instead of 90: eight more moves and settles each.
    assert with_sil.moves_s > without.moves_s + 16 * rig.turntable.settle_s
    # And 32 more views (8 angles x 2 LEDs x 2 parts), each of one 4 ms frame.
    outline = 0.004 + DOWNLOAD_S["simulated"] + rig.light.settle_s
    assert with_sil.views_s == pytest.approx(without.views_s + 32 * outline)


def test_a_silhouette_led_the_plan_does_not_light_is_refused(cli, tmp_path: Path) -> None:
    path = tmp_path / "plan.toml"
    path.write_text(PLAN.replace("channels = [5, 1]", "channels = [5, 2]"))
    code, _, err = cli("config", "check", str(path))
    assert code == 2 and "silhouettes.channels" in err and "[2]" in err
