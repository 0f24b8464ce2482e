"""Build the workspace with colcon and check it is a proper ROS 2 workspace.

Checks, each with a clear failure message:
- ``colcon list`` shows every package under ``src/`` as ``(ros.ament_python)`` (colcon silently
  falls back to plain ``python`` when catkin_pkg rejects a package.xml);
- ``colcon build`` succeeds;
- every console script declared in a package's setup.py lands in ``install/<pkg>/lib/<pkg>/``,
  where ``ros2 run`` looks for it;
- after sourcing ``install/setup.sh``, ament_index_python finds every package.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("bricard_hand_msgs_py", "bricard_hand_kinematics", "bricard_hand_driver")
BIN = Path(sys.executable).parent


def fail(message: str) -> None:
    print(f"check_workspace: FAIL: {message}", file=sys.stderr)
    sys.exit(1)


def colcon(*args: str) -> str:
    env = dict(os.environ, PATH=f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}")
    result = subprocess.run(
        [str(BIN / "colcon"), "--log-base", "log", *args],
        cwd=ROOT, env=env, capture_output=True, text=True, check=False,
    )
    if result.returncode != 0:
        fail(f"colcon {' '.join(args)} exited {result.returncode}:\n{result.stdout}{result.stderr}")
    return result.stdout


def console_scripts(package: str) -> list[str]:
    setup_py = (ROOT / "src" / package / "setup.py").read_text()
    block = re.search(r'"console_scripts":\s*\[(.*?)\]', setup_py, re.S)
    return re.findall(r'"\s*([\w-]+)\s*=', block.group(1)) if block else []


def main() -> int:
    listing = colcon("list", "--base-paths", "src")
    for package in PACKAGES:
        line = next((ln for ln in listing.splitlines() if ln.startswith(package + "\t")), None)
        if line is None:
            fail(f"colcon list does not show {package}:\n{listing}")
        if "(ros.ament_python)" not in line:
            fail(f"colcon sees {package} as {line.split()[-1]}, not (ros.ament_python): "
                 "check its package.xml against catkin_pkg")
    print(f"colcon list: {len(PACKAGES)} packages, all ros.ament_python")

    colcon("build", "--base-paths", "src", "--build-base", "build", "--install-base", "install")
    print("colcon build: ok")

    scripts = 0
    for package in PACKAGES:
        for script in console_scripts(package):
            path = ROOT / "install" / package / "lib" / package / script
            if not (path.is_file() and os.access(path, os.X_OK)):
                fail(f"console script {script} of {package} is not at install/{package}/lib/"
                     f"{package}/{script}, where ros2 run looks")
            scripts += 1
    print(f"console scripts: {scripts} in install/<pkg>/lib/<pkg>/")

    probe = (
        "from ament_index_python.packages import get_package_prefix, get_package_share_directory\n"
        f"for p in {PACKAGES!r}:\n"
        "    get_package_share_directory(p); print(p, get_package_prefix(p))\n"
    )
    result = subprocess.run(
        ["bash", "-c", f'. install/setup.sh && "{sys.executable}" -c "$0"', probe],
        cwd=ROOT, capture_output=True, text=True, check=False,
    )
    if result.returncode != 0:
        fail(f"ament_index_python cannot find the packages after sourcing install/setup.sh:\n"
             f"{result.stdout}{result.stderr}")
    print(f"ament index: {len(PACKAGES)} packages found after sourcing install/setup.sh")
    return 0


if __name__ == "__main__":
    sys.exit(main())
