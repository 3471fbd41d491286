"""``pip install vsenvs`` (no extra) gives working environments and baselines: nothing in vsenvs or baselines may
import what only the ``train``/``jax``/``ray``/``docs`` extras install."""

from __future__ import annotations

import subprocess
import sys
import textwrap

EXTRAS_ONLY = ("torch", "stable_baselines3", "sb3_contrib", "sbx", "jax", "flax", "tensorboard", "matplotlib", "tqdm",
               "rich", "rliable", "ray", "pandas", "PIL", "mkdocs")


def test_environments_and_baselines_run_without_the_extras():
    script = textwrap.dedent(f"""
        import importlib.abc, sys
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path, target=None):
                if name.split('.')[0] in {EXTRAS_ONLY!r}:
                    raise ImportError('only in an extra: ' + name)
        sys.meta_path.insert(0, Block())
        import gymnasium as gym
        import baselines, vsenvs, vsenvs.vector
        for env_id in vsenvs.registry.ids_of_version(0):
            env = gym.make(env_id)
            obs, info = env.reset(seed=0)
            for spec in baselines.default_baselines(env_id):
                baselines.make_baseline(spec, env).predict(obs, info=info)
            env.step(env.action_space.sample())
            env.close()
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")
