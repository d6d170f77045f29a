"""System packages some tests need, installed with apt-get when missing (run by `make test`).

Debian's chromium + chromium-driver (the live view test) and iproute2 (network namespaces). Never
fails the run: without apt (or root) it says so, and the tests that need a package skip with the
reason.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

# package -> the file that shows it is installed
PACKAGES = {"chromium": "/usr/bin/chromium", "chromium-driver": "/usr/bin/chromedriver", "iproute2": "/usr/sbin/ip"}


def missing() -> list[str]:
    return [pkg for pkg, path in PACKAGES.items() if not os.path.exists(path)]


def main() -> int:
    need = missing()
    if not need:
        print("system_deps: chromium, chromedriver and ip are present")
        return 0
    if shutil.which("apt-get") is None:
        print(f"system_deps: {', '.join(need)} missing and apt-get is not available; tests needing them will skip")
        return 0
    if os.geteuid() != 0:
        print(f"system_deps: {', '.join(need)} missing; not root, so not installing (tests needing them will skip)")
        return 0
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-q"], ["apt-get", "install", "-y", "-q", "--no-install-recommends", *need]):
        print("system_deps:", " ".join(cmd), flush=True)
        try:
            done = subprocess.run(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  timeout=900)
        except (OSError, subprocess.TimeoutExpired) as exc:
            print(f"system_deps: {cmd[1]} failed ({exc}); tests needing {', '.join(need)} will skip")
            return 0
        if done.returncode != 0:
            print(done.stdout[-2000:])
            print(f"system_deps: {cmd[1]} exited {done.returncode}; tests needing {', '.join(need)} will skip")
            return 0
    still = missing()
    print(f"system_deps: installed {', '.join(p for p in need if p not in still)}"
          + (f"; still missing {', '.join(still)}" if still else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
