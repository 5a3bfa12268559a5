"""The wheels a device call carries for MuJoCo and MJX (the device image has JAX, not MuJoCo).

    python experiments/device_wheels.py [DIR]   # default .whl, where gpu_run.sh looks

CPython 3.12 manylinux builds of what sfjax imports, with MJX's test models (6.5 of its 7.3 MB)
left out of its wheel: 11.5 MB in all instead of 18, so one call's 64 MiB holds the tree, the
wheels, the libraries' archive (23 MB) and a compilation cache's (up to 15 MB).
"""

from __future__ import annotations

import pathlib
import subprocess
import sys
import zipfile

WHEELS = ["mujoco==4.0.1", "mujoco-core==4.0.1", "mujoco-mjx==3.17.0", "trimesh", "glfw"]
DROP = "mujoco/mjx/test_data/"


def download(folder: pathlib.Path) -> None:
    subprocess.run([sys.executable, "-m", "pip", "download", "-q", "--no-deps", "--only-binary=:all:",
                    "--python-version", "3.12", "--implementation", "cp", "--platform", "manylinux_2_28_x86_64",
                    "-d", str(folder), *WHEELS], check=True)


def strip(wheel: pathlib.Path) -> None:
    """Rewrites the wheel without the DROP folder, its RECORD listing only what stays."""
    trimmed = wheel.with_suffix(".tmp")
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(trimmed, "w", zipfile.ZIP_DEFLATED) as dst:
        for item in src.infolist():
            if item.filename.startswith(DROP):
                continue
            data = src.read(item)
            if item.filename.endswith(".dist-info/RECORD"):
                data = b"".join(line for line in data.splitlines(keepends=True) if not line.startswith(DROP.encode()))
            dst.writestr(item, data)
    trimmed.replace(wheel)


def main() -> None:
    folder = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else ".whl")
    download(folder)
    for wheel in folder.glob("mujoco_mjx-*.whl"):
        strip(wheel)
    for wheel in sorted(folder.glob("*.whl")):
        print(f"{wheel.stat().st_size / 1e6:6.2f} MB  {wheel.name}")


if __name__ == "__main__":
    main()
