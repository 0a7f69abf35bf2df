"""numba's disk cache is keyed by every kernel source (walker._kernel_cache), not by each function's own file."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import walker

PKG = Path(walker.__file__).resolve().parent


def _copy(tmp_path):
    dst = tmp_path / "walker"
    shutil.copytree(PKG, dst, ignore=shutil.ignore_patterns("__pycache__", "data"))
    return dst


def test_digest_follows_kernel_sources_only(tmp_path):
    root = _copy(tmp_path)
    d0 = walker.kernel_sources_digest(root)
    assert d0 == walker.kernel_sources_digest(PKG)  # content, not location
    # a study or the CLI holds no kernel: editing it keeps the cache
    (root / "studies" / "walking.py").write_text((root / "studies" / "walking.py").read_text() + "\n# edit\n")
    (root / "cli.py").write_text((root / "cli.py").read_text() + "\n# edit\n")
    assert walker.kernel_sources_digest(root) == d0
    # a module whose constants a fused kernel inlines (the heading-control sign was stale once)
    f = root / "supraspinal" / "heading.py"
    f.write_text(f.read_text() + "\n# edit\n")
    assert walker.kernel_sources_digest(root) != d0


def test_numba_uses_the_digest_folder_and_respects_the_users(tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "WALKER_NUMBA"))}
    code = "import walker, numba; print(numba.config.CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                         cwd=PKG.parent).stdout.strip()
    assert Path(out).name == walker.kernel_sources_digest(PKG)
    # numba imported first: its config already read the environment, walker still sets the folder
    code2 = "import numba, walker; print(numba.config.CACHE_DIR)"
    out2 = subprocess.run([sys.executable, "-c", code2], env=env, capture_output=True, text=True, check=True,
                          cwd=PKG.parent).stdout.strip()
    assert out2 == out
    mine = str(tmp_path / "mine")
    out3 = subprocess.run([sys.executable, "-c", code], env=dict(env, NUMBA_CACHE_DIR=mine), capture_output=True,
                          text=True, check=True, cwd=PKG.parent).stdout.strip()
    assert out3 == mine
