"""Config validation: every shipped config passes, bad ones name file and key path."""

from __future__ import annotations

from pathlib import Path

import pytest

from rig import __version__
from tests.conftest import CONFIGS

SHIPPED = sorted(CONFIGS.glob("**/*.toml"))


def test_there_is_a_config_of_every_kind() -> None:
    folders = {p.parent.name for p in SHIPPED}
    assert {"rig", "scene", "session", "calibration", "reconstruct"} <= folders


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_shipped_config_validates(cli, path: Path) -> None:
    code, out, err = cli("config", "check", str(path))
    assert code == 0, err
    assert '"name"' in out


def test_version(cli) -> None:
    code, out, _ = cli("--version")
    assert code == 0
    assert out.strip() == f"lumirig {__version__}"


def write(tmp_path: Path, text: str, folder: str = "session") -> Path:
    path = tmp_path / folder / "bad.toml"
    path.parent.mkdir(exist_ok=True)
    path.write_text(text)
    return path


QUICK = (CONFIGS / "session" / "quick.toml").read_text()


def test_out_of_range_value_names_file_and_key_path(cli, tmp_path: Path) -> None:
    path = write(tmp_path, QUICK.replace("[0.002, 0.008, 0.032]", "[0.002, 0.008, -0.01]"))
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: bracket.exposures_s[2]: must be > 0, got -0.01" in err
    assert "Traceback" not in err


def test_unknown_key_is_an_error(cli, tmp_path: Path) -> None:
    path = write(tmp_path, QUICK.replace("current_a = 0.5", "current_a = 0.5\ncurent_ma = 3"))
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: lights.curent_ma: unknown key" in err


def test_wrong_type_is_an_error(cli, tmp_path: Path) -> None:
    path = write(tmp_path, QUICK.replace("count = 4", 'count = "four"'))
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: turntable.count: expected an integer, got str 'four'" in err


def test_nested_list_item_in_rig_config(cli, tmp_path: Path) -> None:
    text = (CONFIGS / "rig" / "lab.toml").read_text()
    text = text.replace('index = 3, name = "left-high", max_current_a = 0.7',
                        'index = 3, name = "left-high", max_current_a = 12.0')
    path = write(tmp_path, text, folder="rig")
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: light.channels[2].max_current_a: must be <= 10, got 12.0" in err


def test_every_error_of_a_file_is_reported(cli, tmp_path: Path) -> None:
    text = QUICK.replace("count = 4", "count = 0").replace("current_a = 0.5", "current_a = -1.0")
    path = write(tmp_path, text)
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert "turntable.count: must be >= 1, got 0" in err
    assert "lights.current_a: must be > 0, got -1.0" in err


def test_missing_key(cli, tmp_path: Path) -> None:
    path = write(tmp_path, QUICK.replace("[bracket]\nexposures_s = [0.002, 0.008, 0.032]", ""))
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: bracket: required key is missing" in err


def test_missing_file_and_bad_toml(cli, tmp_path: Path) -> None:
    code, _, err = cli("config", "check", str(tmp_path / "nope.toml"))
    assert code == 2
    assert "no such config file" in err
    path = write(tmp_path, "name = 'x'\n[turntable\n")
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: not valid TOML" in err


def test_unknown_kind(cli, tmp_path: Path) -> None:
    path = write(tmp_path, 'kind = "planet"\nname = "x"\n', folder="misc")
    code, _, err = cli("config", "check", str(path))
    assert code == 2
    assert f"{path}: kind: expected one of" in err


def test_debug_shows_the_traceback(tmp_path: Path) -> None:
    from rig.cli.main import main
    from rig.errors import ConfigError

    with pytest.raises(ConfigError):
        main(["--debug", "config", "check", str(tmp_path / "nope.toml")])


def test_bad_option_exits_2(cli) -> None:
    code, _, err = cli("config", "check", "--no-such-option")
    assert code == 2
    assert "No such option" in err


def test_debug_shows_the_traceback_before_or_after_the_subcommand(tmp_path) -> None:
    from rig.cli.main import main
    from rig.errors import LumirigError

    missing = str(tmp_path / "missing.toml")
    assert main(["config", "check", missing]) == 2
    for args in (["--debug", "config", "check", missing], ["config", "check", missing,
                                                           "--debug"]):
        with pytest.raises(LumirigError):
            main(args)


@pytest.mark.parametrize(("table", "key"), [
    ('[turntable]\nangles_deg = [0.0, 90.0, 0.0]\n', "angles_deg"),
    ('[turntable]\ncount = 2\n[lights]\nchannels = [1, 3, 1]\ncurrent_a = 0.5\n', "channels"),
    ('[turntable]\ncount = 2\n[bracket]\nexposures_s = [0.01, 0.01]\n', "exposures_s"),
])
def test_a_plan_that_repeats_a_view_is_refused(cli, tmp_path: Path, table: str,
                                               key: str) -> None:
    base = {"lights": '[lights]\nchannels = [1]\ncurrent_a = 0.5\n',
            "bracket": '[bracket]\nexposures_s = [0.01]\n'}
    text = 'kind = "plan"\nname = "dup"\nparts = ["object"]\n' + table
    for name, default in base.items():
        if f"[{name}]" not in table:
            text += default
    path = tmp_path / "plan.toml"
    path.write_text(text)
    code, _, err = cli("config", "check", str(path))
    assert code == 2 and key in err and "more than once" in err


def test_a_rig_whose_scene_file_is_missing_is_invalid_and_json_says_so(cli,
                                                                      tmp_path: Path) -> None:
    import json

    from tests.rigs import sim_rig_file

    rig = sim_rig_file(tmp_path, scene=tmp_path / "gone.toml")
    code, _, err = cli("config", "check", str(rig))
    assert code == 2 and "simulation.scene: no such file" in err and "gone.toml" in err
    code, out, _ = cli("config", "check", "--json", str(rig), str(CONFIGS / "rig" / "sim.toml"))
    assert code == 2
    doc = json.loads(out)
    assert doc["valid"] is False
    assert [f["valid"] for f in doc["files"]] == [False, True]
    assert doc["files"][1]["kind"] == "rig" and "turntable" in doc["files"][1]["config"]


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_and_infinity_are_refused_in_any_config(cli, tmp_path: Path, value: str) -> None:
    """They would reach truth.json and calibration outputs as invalid JSON."""
    path = tmp_path / "scene.toml"
    path.write_text(f'kind = "scene"\nname = "s"\n[camera]\nfx = {value}\n'
                    '[[object.materials]]\nfamily = "lafortune"\ndiffuse = [0.5, 0.5, 0.5]\n'
                    'lobes = [{ cxy = [-1.0, -1.0, -1.0], cz = [1.0, 1.0, 1.0], n = 10.0 }]\n')
    code, _, err = cli("config", "check", str(path))
    assert code == 2 and "camera.fx" in err
