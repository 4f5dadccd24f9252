"""Commands start at once: `lumirig --help`, `--version` and every command's `--help` import
none of the heavy libraries (each costs tenths of a second to seconds before anything is
printed); a command loads them when it runs."""

from __future__ import annotations

import json
import subprocess
import sys

# pydantic is not among them: typer itself imports it to read a command's parameters.
HEAVY = ("numpy", "cv2", "trimesh", "pyrender", "numba", "scipy", "OpenEXR", "dask", "pyceres",
         "pycolmap", "gphoto2", "serial")

PROBE = """
import json
import sys
import typer
from rig.cli.main import app, main

def paths(command, prefix):
    yield prefix
    for name, sub in getattr(command, "commands", {}).items():
        yield from paths(sub, [*prefix, name])

every = list(paths(typer.main.get_command(app), []))
codes = [main([*path, "--help"]) for path in every] + [main(["--version"])]
loaded = sorted({m.split(".")[0] for m in sys.modules} & set(sys.argv[1:]))
print("RESULT" + json.dumps([len(every), sorted(set(codes)), loaded]))
"""


def test_help_and_version_import_no_heavy_library() -> None:
    out = subprocess.run([sys.executable, "-c", PROBE, *HEAVY], capture_output=True,
                         text=True, check=True).stdout
    count, codes, loaded = json.loads(out.rsplit("RESULT", 1)[1])
    assert count > 15, out[-2000:]  # the root, its groups and their commands
    assert codes == [0] and loaded == [], (codes, loaded)


def test_a_command_still_loads_what_it_needs_when_it_runs(tmp_path) -> None:
    """The lazy imports are not lost: `config check` reads and validates a config file."""
    bad = tmp_path / "rig.toml"
    bad.write_text('kind = "rig"\nname = 3\n')
    done = subprocess.run([sys.executable, "-c", "import sys; from rig.cli.main import main; "
                           f"sys.exit(main(['config', 'check', {str(bad)!r}]))"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and "rig.toml" in done.stderr, done.stderr
