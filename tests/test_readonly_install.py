"""A read-only installation works: the compiled kernels cannot be cached next to the sources, so importing vsenvs
puts numba's cache in the user folder (``$XDG_CACHE_HOME/vsenvs/numba``, ``~/.cache/vsenvs/numba``), or in the
temp folder when that is not writable either (see the docstring of ``vsenvs/__init__.py``).

The package is copied into ``tmp_path`` and made read-only for real: a read-only bind mount in a private mount
namespace (``unshare -m``), which refuses writes even to root (file modes do not: root ignores them)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import vsenvs

ROOT = Path(vsenvs.__file__).resolve().parent


def _can_mount_read_only(tmp_path: Path) -> bool:
    probe = tmp_path / "probe"
    probe.mkdir()
    if shutil.which("unshare") is None:
        return False
    cmd = f"mount --bind {probe} {probe} && mount -o remount,bind,ro {probe} && ! touch {probe}/f 2>/dev/null"
    return subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True).returncode == 0


def _run_read_only(tmp_path: Path, code: str, home_writable: bool = True) -> subprocess.CompletedProcess:
    """Run ``code`` with a read-only copy of the package first on the path (and a read-only HOME if asked)."""
    if not _can_mount_read_only(tmp_path):
        pytest.skip("read-only bind mounts need unshare -m and mount (root in a mount namespace)")
    site = tmp_path / "site"
    shutil.copytree(ROOT, site / "vsenvs", ignore=shutil.ignore_patterns("__pycache__"))
    home, tmp = tmp_path / "home", tmp_path / "tmp"
    home.mkdir()
    tmp.mkdir()
    mounts = [site] + ([] if home_writable else [home])
    script = " && ".join(f"mount --bind {m} {m} && mount -o remount,bind,ro {m}" for m in mounts)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME", "PYTHONPATH")}
    env.update(HOME=str(home), TMPDIR=str(tmp), PYTHONPATH=str(site))
    cmd = f'{script} && exec "{sys.executable}" -c "$VSENVS_CODE"'
    env["VSENVS_CODE"] = textwrap.dedent(code)
    return subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True, env=env, timeout=600,
                          cwd=tmp)


CHECK_KERNEL = """
    import os, numpy as np, vsenvs
    assert vsenvs.__file__.startswith(os.environ["PYTHONPATH"]), vsenvs.__file__
    from vsenvs.geometry import check_pose
    check_pose("M", np.eye(4))  # compiles (and caches) a kernel
    print(os.environ["NUMBA_CACHE_DIR"])
"""


def _cached_kernels(folder: Path) -> list[Path]:
    return list(folder.rglob("*.nbi")) if folder.exists() else []


def test_read_only_install_caches_kernels_in_the_user_folder(tmp_path):
    result = _run_read_only(tmp_path, CHECK_KERNEL)
    assert result.returncode == 0, result.stderr
    user = tmp_path / "home" / ".cache" / "vsenvs" / "numba"
    assert result.stdout.strip() == str(user)
    assert _cached_kernels(user), "no kernel cached in the user folder"
    assert not list((tmp_path / "site").rglob("__pycache__"))


def test_read_only_install_and_home_falls_back_to_the_temp_folder(tmp_path):
    result = _run_read_only(tmp_path, CHECK_KERNEL, home_writable=False)
    assert result.returncode == 0, result.stderr
    folder = tmp_path / "tmp" / f"vsenvs-numba-{os.getuid()}"
    assert result.stdout.strip() == str(folder)
    assert _cached_kernels(folder)


def test_numba_cache_dir_given_by_the_user_is_kept(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "mine"))
    code = "import os, vsenvs; print(os.environ['NUMBA_CACHE_DIR'], vsenvs.KERNEL_CACHE_DIR)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    assert out.split() == [str(tmp_path / "mine"), "None"]


@pytest.mark.slow
def test_an_environment_runs_from_a_read_only_install(tmp_path):
    code = """
        import os, numpy as np, gymnasium as gym, vsenvs
        env = gym.make("vsenvs/PointDepth-v0", robot="free")
        env.reset(seed=0)
        for _ in range(5):
            obs, reward, *_ = env.step(np.zeros(6))
        assert np.isfinite(obs).all() and np.isfinite(reward)
        print(os.environ["NUMBA_CACHE_DIR"])
    """
    result = _run_read_only(tmp_path, code)
    assert result.returncode == 0, result.stderr
    assert len(_cached_kernels(tmp_path / "home" / ".cache" / "vsenvs" / "numba")) >= 5


@pytest.mark.slow
def test_the_parallel_warm_up_of_a_read_only_install_caches_in_the_user_folder(tmp_path):
    code = """
        import os, json, gymnasium as gym, vsenvs, vsenvs.compile as vc
        from numba.core import event
        results, compiled = [], []
        original = vc.compile_selection
        vc.compile_selection = lambda rows, workers=None: results.append(original(rows, workers)) or results[-1]
        os.environ["VSENVS_COMPILE_WORKERS"] = "2"
        env = gym.make("vsenvs/PointDepth-v0")
        class Listener(event.Listener):
            def on_start(self, ev):
                pass
            def on_end(self, ev):
                compiled.append(ev.data["dispatcher"].py_func.__qualname__)
        event.register("numba:compile", Listener())
        env.reset(seed=0)
        env.action_space.seed(0)
        env.step(env.action_space.sample())
        print(json.dumps([results, compiled]))
    """
    result = _run_read_only(tmp_path, code)
    assert result.returncode == 0, result.stderr
    (warm,), compiled = json.loads(result.stdout.strip().splitlines()[-1])
    assert warm["missing"] > 0 and warm["helpers"] == 1
    assert compiled == [], "reset or step compiled: the helper did not write where the process reads"
    assert _cached_kernels(tmp_path / "home" / ".cache" / "vsenvs" / "numba")
    assert not list((tmp_path / "site").rglob("__pycache__"))
