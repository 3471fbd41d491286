"""``vsenvs compile`` / ``python -m vsenvs.compile`` (run by ``make install``), the per-environment kernel
selection (``vsenvs/kernels.json``) and the parallel warm-up an environment runs when it is made with an empty
kernel cache.

The selection checks are real: in a new process with an empty cache, compiling only an environment's selection
must leave nothing to compile for its ``gym.make``, first ``reset`` and first ``step`` (numba's compile events,
which fire on a cache miss only, are counted)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from numba.core.types import Type

import vsenvs
from agents.cli import main as cli_main
from vsenvs.compile import compile_kernels, main
from vsenvs.kernel_cache import (
    KERNELS_FILE,
    _kernel,
    _parse_type,
    _run_tasks,
    _tasks,
    _type_names,
    _type_text,
    compile_workers,
    kernel_selection,
    warm_up,
)

ROOT = Path(vsenvs.__file__).resolve().parent.parent

# Makes, resets and steps one environment and prints every compile numba ran during it (and the warm-up result).
FIRST_USE = textwrap.dedent("""
    import json, sys
    import gymnasium as gym
    from numba.core import event
    import vsenvs, vsenvs.kernel_cache as vc
    compiled = []
    class Listener(event.Listener):
        def on_start(self, ev):
            pass
        def on_end(self, ev):
            d = ev.data["dispatcher"]
            compiled.append([phase, f"{d.py_func.__module__}:{d.py_func.__qualname__}"])
    warm = []
    original = vc.compile_selection
    vc.compile_selection = lambda rows, workers=None: warm.append(original(rows, workers)) or warm[-1]
    event.register("numba:compile", Listener())
    phase = "make"
    env = gym.make(sys.argv[1])
    phase = "reset"
    env.reset(seed=0)
    phase = "step"
    env.action_space.seed(0)
    env.step(env.action_space.sample())
    env.close()
    print(json.dumps({"compiled": compiled, "warm_up": warm}))
""")


def _run(args: list[str], cache: Path, workers: str) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env.update(NUMBA_CACHE_DIR=str(cache), VSENVS_COMPILE_WORKERS=workers,
               PYTHONPATH=os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]))
    result = subprocess.run([sys.executable, *args], capture_output=True, text=True, env=env, timeout=1200,
                            cwd=cache.parent)
    assert result.returncode == 0, result.stderr
    return result


def test_compile_runs_every_registered_environment():
    seconds = compile_kernels(steps=1)
    assert tuple(seconds) == vsenvs.ENV_IDS
    assert all(s >= 0.0 for s in seconds.values())


def test_compile_rejects_an_unknown_id_before_running_anything(capsys):
    with pytest.raises(SystemExit) as excinfo:
        main(["--envs", "vsenvs/Nope-v0", "--quiet"])
    assert excinfo.value.code == 2
    assert "vsenvs/PointDepth-v0" in capsys.readouterr().err


def test_vsenvs_compile_subcommand_runs_and_rejects_bad_arguments(capsys):
    with pytest.raises(SystemExit):
        cli_main(["--help"])
    assert "compile" in capsys.readouterr().out
    assert cli_main(["compile", "--envs", "vsenvs/PointDepth-v0"]) == 0
    assert "vsenvs/PointDepth-v0" in capsys.readouterr().out
    assert cli_main(["compile", "--kernels", "--envs", "vsenvs/PointDepth-v0"]) == 0
    assert "kernels selected" in capsys.readouterr().out
    for bad, message in ((["--envs", "vsenvs/Nope-v0"], "vsenvs/PointDepth-v0"), (["--workers", "0"], "--workers")):
        with pytest.raises(SystemExit) as excinfo:
            cli_main(["compile", "--kernels", *bad, "--quiet"])
        assert excinfo.value.code == 2
        err = capsys.readouterr().err
        assert err.startswith("vsenvs compile: error:") and message in err


def test_compile_workers_reads_the_variable(monkeypatch):
    monkeypatch.setenv("VSENVS_COMPILE_WORKERS", "3")
    assert compile_workers() == 3
    monkeypatch.setenv("VSENVS_COMPILE_WORKERS", "0")
    assert compile_workers() == 1
    monkeypatch.delenv("VSENVS_COMPILE_WORKERS")
    assert warm_up("vsenvs/PointDepth-v0") is None  # off unless asked for (measured slower on shared cores)
    monkeypatch.setenv("VSENVS_COMPILE_WORKERS", "1")
    assert warm_up("vsenvs/PointDepth-v0") is None
    monkeypatch.setenv("VSENVS_COMPILE_WORKERS", "many")
    with pytest.raises(ValueError, match="VSENVS_COMPILE_WORKERS must be an integer, got 'many'"):
        compile_workers()


def test_every_environment_has_a_selection_of_existing_kernels_and_rebuildable_types():
    data = json.loads(KERNELS_FILE.read_text())
    assert tuple(data["envs"]) == vsenvs.ENV_IDS
    names = _type_names()
    for env_id in vsenvs.ENV_IDS:
        rows = kernel_selection(env_id)
        assert rows, env_id
        for row in rows:
            assert _kernel(row["kernel"]) is not None, (env_id, row["kernel"])
            types = tuple(_parse_type(a, names) for a in row["args"])
            assert all(isinstance(t, Type) for t in types), row
            assert tuple(_parse_type(_type_text(t, names), names) for t in types) == types


def test_tasks_put_every_callee_before_its_callers():
    rows = kernel_selection("vsenvs/IBVSReach-v0")
    tasks = _tasks(rows)
    keys = [t["kernel"] for t in tasks]
    assert sorted(keys) == sorted({r["kernel"] for r in rows})
    by_key = {t["kernel"]: t for t in tasks}
    # the Panda's step calls plan, which calls factorize: read from the sources, not from the selection
    assert "vsenvs.sim.resolved_rate:plan" in by_key["vsenvs.sim.resolved_rate:kinematic_step_into"]["calls"]
    assert "vsenvs.sim.resolved_rate:factorize" in by_key["vsenvs.sim.resolved_rate:plan"]["calls"]
    for task in tasks:  # the priority (longest chain to a kernel nothing calls) of a callee exceeds its callers'
        for callee in task["calls"]:
            assert by_key[callee]["rank"] > task["rank"]


def _assert_selection_covers(env_id: str, tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    _run(["-m", "vsenvs.compile", "--kernels", "--envs", env_id, "--workers", "2", "--quiet"], cache, "2")
    assert list(cache.rglob("*.nbi")), "nothing was cached"
    # warm-up off: whatever the selection missed would compile here
    out = json.loads(_run(["-c", FIRST_USE, env_id], cache, "0").stdout.strip().splitlines()[-1])
    assert out["compiled"] == [] and out["warm_up"] == []


def test_the_selection_covers_the_first_reset_and_step_of_point_depth(tmp_path):
    _assert_selection_covers("vsenvs/PointDepth-v0", tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("env_id", [e for e in vsenvs.ENV_IDS if e != "vsenvs/PointDepth-v0"])
def test_the_selection_covers_the_first_reset_and_step_of(env_id, tmp_path):
    _assert_selection_covers(env_id, tmp_path)


def test_making_an_environment_with_an_empty_cache_compiles_its_selection_in_parallel(tmp_path):
    cache = tmp_path / "cache"
    out = json.loads(_run(["-c", FIRST_USE, "vsenvs/IBVSReach-v0"], cache, "2").stdout.strip().splitlines()[-1])
    (warm,) = out["warm_up"]
    assert warm["missing"] > 0 and warm["helpers"] == 1
    assert [c for c in out["compiled"] if c[0] != "make"] == [], "reset or step compiled a kernel"
    again = json.loads(_run(["-c", FIRST_USE, "vsenvs/IBVSReach-v0"], cache, "2").stdout.strip().splitlines()[-1])
    assert again["compiled"] == [] and again["warm_up"][0]["missing"] == 0 and again["warm_up"][0]["helpers"] == 0


def test_the_scheduler_ends_on_kernels_calling_each_other_and_on_helpers_that_died(tmp_path):
    # names of no kernel: nothing compiles, only the claims and the done marks are exercised
    cycle = [{"kernel": "x:a", "sigs": [], "calls": ["x:b"]}, {"kernel": "x:b", "sigs": [], "calls": ["x:a"]}]
    (tmp_path / "cycle").mkdir()
    _run_tasks(tmp_path / "cycle", cycle)
    assert sorted(p.name for p in (tmp_path / "cycle").iterdir()) == ["0.claim", "0.done", "1.claim", "1.done"]
    chain = [{"kernel": "x:a", "sigs": [], "calls": []}, {"kernel": "x:b", "sigs": [], "calls": ["x:a"]}]
    (tmp_path / "dead").mkdir()
    (tmp_path / "dead" / "0.claim").touch()  # claimed by a helper that then died
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    _run_tasks(tmp_path / "dead", chain, [dead])
    assert (tmp_path / "dead" / "1.done").exists() and not (tmp_path / "dead" / "0.done").exists()
