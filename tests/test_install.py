"""The package installs from a wheel as `pipx install .` would (a fresh venv, the wheel
built from the source tree): `gcs` and `sitl-stub` work from any folder, the paper mission
and the scenario suite come with it, the version is the project's. The dependencies are
this venv's (no download in the test); the package itself comes only from the wheel."""

import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.timeout(300)


def test_the_wheel_carries_the_missions_and_the_page_and_installs_both_commands(tmp_path):
    src = tmp_path / "src"
    for part in ("gcs", "sitl_stub", "px4wire"):
        shutil.copytree(ROOT / part, src / part, ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    for part in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / part, src / part)
    dist = tmp_path / "dist"
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                            "-w", str(dist), str(src)], capture_output=True, text=True, timeout=240)
    assert built.returncode == 0, built.stderr
    wheel = next(dist.glob("formation_gcs-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    version = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    assert wheel.name.startswith(f"formation_gcs-{version}-")
    scenarios = len(list((ROOT / "gcs" / "mission" / "bundled" / "scenarios").glob("*.json")))
    bundled = "gcs/mission/bundled/"
    assert bundled + "paper.json" in names and len([n for n in names if n.startswith(bundled + "scenarios/")
                                                    and n.endswith(".json")]) == scenarios
    assert {"gcs/ui/web/static/index.html", "gcs/ui/web/static/map.js", "gcs/ui/web/static/map.css",
            "gcs/mission/mission.schema.json"} <= names

    env = tmp_path / "env"
    subprocess.run([sys.executable, "-m", "venv", str(env)], check=True, timeout=120)
    site = next((env / "lib").glob("python3.*/site-packages"))
    # numpy, scipy, ... from the venv running the tests; a path from a .pth file is not a
    # site folder, so that venv's own .pth files (its editable install of gcs) stay inactive
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    inst = subprocess.run([str(env / "bin" / "python"), "-m", "pip", "install", "--no-deps", "--no-index", "-q",
                           str(wheel)], capture_output=True, text=True, timeout=240)
    assert inst.returncode == 0, inst.stderr
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    def run(*cmd: str) -> subprocess.CompletedProcess:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=elsewhere)

    where = run(str(env / "bin" / "python"), "-c", "import gcs, sitl_stub; print(gcs.__file__, sitl_stub.__file__)")
    assert where.returncode == 0 and all(str(site) in f for f in where.stdout.split()), where.stdout + where.stderr
    assert run(str(env / "bin" / "gcs"), "--version").stdout.strip() == f"gcs {version}"
    check = run(str(env / "bin" / "gcs"), "check", "paper")
    assert check.returncode == 0 and "valid mission 'paper'" in check.stdout, check.stderr
    assert run(str(env / "bin" / "gcs"), "check", "head_on").returncode == 0
    stub = run(str(env / "bin" / "sitl-stub"), "--help")
    assert stub.returncode == 0 and "--speed-factor" in stub.stdout
