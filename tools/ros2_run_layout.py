"""Put each EWB package's executables where ``ros2 run`` looks: ``<prefix>/lib/<pkg>/<exe>``.

pip installs console scripts into ``<venv>/bin``; colcon (setup.cfg) into ``lib/<pkg>/``. The
venv is the ament prefix of a ``make setup`` install (its ``share/ament_index`` has the
packages), so the same executables are linked under ``<venv>/lib/<pkg>/`` too.
Usage: python tools/ros2_run_layout.py PKG [PKG ...]
"""

from __future__ import annotations

import sys
from importlib.metadata import distribution
from pathlib import Path


def main(packages: list[str]) -> int:
    prefix = Path(sys.prefix)
    for pkg in packages:
        target = prefix / 'lib' / pkg
        target.mkdir(parents=True, exist_ok=True)
        for ep in distribution(pkg).entry_points:
            if ep.group != 'console_scripts':
                continue
            link = target / ep.name
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(prefix / 'bin' / ep.name)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
