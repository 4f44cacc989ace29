"""Names of the built-in batched simulators, so that adapters can build them from a short name.

``make_batched("3s5z", num_worlds=8)`` builds a batched combat env; MPE tasks register their own
names (e.g. ``"cooperative_navigation"``). Gymnasium ids registered by ``graphmarl_envs`` map onto the
same factories (``batched_name_for_gym_id``).
"""

from __future__ import annotations

import inspect
from typing import Any, Callable

from graphmarl_envs.batched import BatchedMultiAgentEnv

BatchedFactory = Callable[..., BatchedMultiAgentEnv]

_FACTORIES: dict[str, tuple[BatchedFactory, dict[str, Any]]] = {}
_GYM_IDS: dict[str, str] = {}


def register_batched(name: str, factory: BatchedFactory, gym_id: str | None = None, **defaults: Any) -> None:
    """Register ``factory(num_worlds=..., **defaults, **kwargs)`` under ``name`` (and a gymnasium id)."""
    _FACTORIES[name] = (factory, defaults)
    if gym_id is not None:
        _GYM_IDS[gym_id] = name


def batched_names() -> list[str]:
    return sorted(_FACTORIES)


def is_batched_name(name: str) -> bool:
    return name in _FACTORIES or name in _GYM_IDS


def batched_name_for_gym_id(gym_id: str) -> str | None:
    return _GYM_IDS.get(gym_id)


def make_batched(name: str, num_worlds: int = 1, **kwargs: Any) -> BatchedMultiAgentEnv:
    """Build the batched simulator registered under ``name`` (a short name or a gymnasium id)."""
    name = _GYM_IDS.get(name, name)
    if name not in _FACTORIES:
        raise ValueError(f"unknown environment {name!r}; built-in names are {batched_names()}")
    factory, defaults = _FACTORIES[name]
    return factory(num_worlds=num_worlds, **{**defaults, **kwargs})


def resolved_options(name: str, **kwargs: Any) -> dict[str, Any]:
    """The options the simulator registered under ``name`` is built with from ``kwargs``: every argument
    of its factory but ``num_worlds``, the registered and the factory's own defaults filled in. Two runs
    whose options differ train on different envs even where their ``env_kwargs`` agree (a default may
    have changed between them). A name that is not registered (a third-party env) gives ``kwargs``.

    :raises TypeError: ``kwargs`` holds an argument the factory does not take
    """
    name = _GYM_IDS.get(name, name)
    if name not in _FACTORIES:
        return dict(kwargs)
    factory, defaults = _FACTORIES[name]
    bound = inspect.signature(factory).bind(**{**defaults, **kwargs})
    bound.apply_defaults()
    options = dict(bound.arguments)
    options.pop("num_worlds", None)
    return options
