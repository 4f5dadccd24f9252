"""Port paths of a simulated rig: lumirig never replaces or removes what it did not create,
replaces its own stale links, and refuses a path another live server holds."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from rig.errors import ConfigError
from sim.virtual_rig import VirtualRig
from tests.rigs import sim_rig, sim_rig_file, small_scene_file


def _occupy(path: Path, kind: str) -> None:
    if kind == "file":
        path.write_text("user data\n")
    elif kind == "folder":
        path.mkdir()
        (path / "keep.txt").write_text("user data\n")
    else:
        target = path.parent / "target.txt"
        target.write_text("user data\n")
        path.symlink_to(target)


@pytest.mark.parametrize("kind", ["file", "folder", "foreign link"])
def test_something_at_a_port_path_is_refused_and_left_as_it_was(cli, tmp_path: Path,
                                                               kind: str) -> None:
    rig = sim_rig_file(tmp_path, scene=small_scene_file(tmp_path))
    port = tmp_path / "turntable"
    _occupy(port, kind)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = cli("devices", "check", str(rig))
    assert code == 2, err
    assert str(port) in err and "turntable.port" in err and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if kind == "file":
        assert port.read_text() == "user data\n"
    elif kind == "folder":
        assert (port / "keep.txt").read_text() == "user data\n"
    else:
        assert port.is_symlink() and port.resolve() == tmp_path / "target.txt"


def test_a_stale_link_of_a_dead_server_is_replaced_and_removed_at_the_end(tmp_path: Path) -> None:
    config = sim_rig(tmp_path, scene=small_scene_file(tmp_path))
    for name in ("turntable", "light"):
        (tmp_path / name).symlink_to("/dev/pts/9999")  # a pty of a server that died
    with VirtualRig(config) as virtual:
        assert os.readlink(tmp_path / "turntable") == virtual.ports[0]._link != "/dev/pts/9999"
    assert not os.path.lexists(tmp_path / "turntable")
    assert not os.path.lexists(tmp_path / "light")


def test_a_link_to_another_programs_live_pty_is_refused_and_kept(tmp_path: Path) -> None:
    """A mixed rig: the light's port is a link to a live pty that another program serves
    (a bridge to a real device); the simulated turntable must not take it over."""
    config = sim_rig(tmp_path, scene=small_scene_file(tmp_path))
    master, slave = os.openpty()
    try:
        live = os.ttyname(slave)
        (tmp_path / "light").symlink_to(live)
        with pytest.raises(ConfigError, match=r"light.port: .*live pseudo-terminal .*no lumirig"):
            VirtualRig(config).start()
        assert os.readlink(tmp_path / "light") == live
        assert not os.path.lexists(tmp_path / "turntable"), "the port it did create is removed"
    finally:
        os.close(slave)
        os.close(master)


def test_a_second_server_on_the_same_ports_is_refused(tmp_path: Path) -> None:
    config = sim_rig(tmp_path, scene=small_scene_file(tmp_path))
    with VirtualRig(config) as first:
        with pytest.raises(ConfigError, match=f"served by pid {os.getpid()}"):
            VirtualRig(config).start()
        # The first one still serves its ports.
        assert os.readlink(tmp_path / "turntable") == first.ports[0]._link


def test_a_dry_run_serves_opens_and_removes_no_port(cli, tmp_path: Path) -> None:
    import tempfile

    from tests.rigs import plan_file

    rig = sim_rig_file(tmp_path, scene=small_scene_file(tmp_path))
    plan = plan_file(tmp_path)
    mine = f"lumirig-simcam-{os.getpid()}-*"  # other workers' cameras come and go meanwhile
    spools = set(Path(tempfile.gettempdir()).glob(mine))
    code, _, err = cli("capture", str(rig), str(plan), "--out", str(tmp_path / "out"),
                       "--dry-run")
    assert code == 0, err
    assert not os.path.lexists(tmp_path / "turntable") and not (tmp_path / "out").exists()
    assert set(Path(tempfile.gettempdir()).glob(mine)) == spools
    with VirtualRig(sim_rig(tmp_path, scene=small_scene_file(tmp_path))) as served:
        code, _, err = cli("capture", str(rig), str(plan), "--out", str(tmp_path / "out"),
                           "--dry-run")
        assert code == 0, err
        assert os.readlink(tmp_path / "turntable") == served.ports[0]._link
