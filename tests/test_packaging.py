"""The built wheel carries its assets and works from any directory; pyproject lists every sub-package."""

import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]
ROOTS = {
    "elden_kitchen": "elden_kitchen",
    "skills": "elden_kitchen.skills",
    "agent": "elden_kitchen.agent",
    "assets": "elden_kitchen.assets",
}


def test_every_subpackage_is_listed_in_pyproject():
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = set()
    for folder, name in ROOTS.items():
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT / folder).parts
            on_disk.add(".".join((name, *rel)))
    assert on_disk - listed == set(), "add these to [tool.setuptools] packages in pyproject.toml"


def test_wheel_installed_elsewhere_finds_its_assets(tmp_path):
    wheel_dir = tmp_path / "wheel"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(ROOT),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(wheel_dir),
        ],
        check=True,
        capture_output=True,
    )
    (wheel,) = wheel_dir.glob("*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True)
    py = venv / "bin" / "python"
    site = Path(
        subprocess.check_output(
            [str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], text=True
        ).strip()
    )
    # Install the wheel's files alone (no network); dependencies come from this test's environment via a .pth.
    import zipfile

    zipfile.ZipFile(wheel).extractall(site)
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    code = (
        "import elden_kitchen, pathlib; from elden_kitchen.scene import build_scene, asset_dir;"
        "s = build_scene(); print(elden_kitchen.__file__); print(asset_dir()); print(s.model.nbody)"
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([str(py), "-c", code], cwd=elsewhere, capture_output=True, text=True, env=env)
    assert out.returncode == 0, out.stderr
    pkg_file, assets, nbody = out.stdout.split()
    assert pkg_file.startswith(str(site)), f"imported {pkg_file}, not the installed wheel"
    assert assets.startswith(str(site)) and int(nbody) > 20
    assert re.search(r"elden_kitchen/assets/panda/panda.xml", "\n".join(zipfile.ZipFile(wheel).namelist()))
