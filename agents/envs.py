"""Checked construction of vsenvs environments for training, evaluation and recording.

Every check here runs before anything is trained, rendered or written: an unknown id, an environment whose module is
not available, or a keyword the environment does not take raises ``ValueError`` naming the valid choices.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

import vsenvs
from vsenvs.registry import env_spec

__all__ = ["check_env_id", "env_class", "env_arguments", "check_env_kwargs", "make_env", "env_slug"]


def check_env_id(env_id: str) -> str:
    """Return ``env_id`` if it is in the registry (:data:`vsenvs.ENV_IDS`); ValueError listing the ids otherwise."""
    return env_spec(env_id).id


def env_class(env_id: str) -> type:
    """The environment class of ``env_id``'s registry entry (:func:`vsenvs.registry.env_spec`; its module is
    imported).

    Raises:
        ValueError: an unknown id, or a registered id whose module cannot be imported yet.
    """
    module_name, _, cls_name = env_spec(env_id).entry_point.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        available = [e for e in vsenvs.ENV_IDS if _importable(e)]
        raise ValueError(f"environment {env_id!r} is registered but its module {module_name!r} is not available "
                         f"({exc}); the environments that can be made are: {', '.join(available)}") from exc
    return getattr(module, cls_name)


def _importable(env_id: str) -> bool:
    try:
        importlib.import_module(env_spec(env_id).entry_point.partition(":")[0])
    except ModuleNotFoundError:
        return False
    return True


def env_arguments(env_id: str) -> tuple[str, ...]:
    """Names of the keyword arguments the environment's constructor accepts, its base classes' included (the
    constructors that forward ``**kwargs`` are followed up the class hierarchy)."""
    names: list[str] = []
    for cls in env_class(env_id).__mro__:
        init = cls.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        forwards = False
        for p in params:
            if p.name == "self" or p.kind == p.VAR_POSITIONAL:
                continue
            if p.kind == p.VAR_KEYWORD:
                forwards = True
            elif p.name not in names:
                names.append(p.name)
        if not forwards:
            break
    return tuple(names)


def check_env_kwargs(env_id: str, env_kwargs: Mapping[str, Any] | None) -> dict[str, Any]:
    """``env_kwargs`` as a dict, checked against :func:`env_arguments` (ValueError listing the accepted names)."""
    kwargs = dict(env_kwargs or {})
    accepted = env_arguments(env_id)
    unknown = sorted(set(kwargs) - set(accepted))
    if unknown:
        raise ValueError(f"env_kwargs: {env_id} takes no argument {', '.join(map(repr, unknown))}; "
                         f"its arguments are: {', '.join(accepted)}")
    return kwargs


def make_env(env_id: str, env_kwargs: Mapping[str, Any] | None = None, **make_kwargs: Any) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)`` after :func:`check_env_kwargs`; the environment's own ValueErrors (a bad
    value) propagate unchanged. ``make_kwargs`` go to ``gym.make`` (e.g. ``render_mode``). An environment made with
    ``estimator="agent"`` comes in :class:`vsenvs.wrappers.FlatPrediction` (one Box action: motion, prediction)."""
    from vsenvs.wrappers import flat_if_agent

    kwargs = check_env_kwargs(env_id, env_kwargs)
    kwargs.update(make_kwargs)
    return flat_if_agent(gym.make(env_id, **kwargs))


def env_slug(env_id: str) -> str:
    """A file-name friendly form of an id: ``"vsenvs/PointDepth-v0"`` -> ``"PointDepth-v0"``."""
    return env_id.split("/")[-1]
