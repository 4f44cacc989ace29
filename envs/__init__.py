"""graphmarl_envs: fast batched multi-agent simulators with PettingZoo and gymnasium interfaces.

Importing the package registers every built-in simulator under a short name for
``make_batched`` (combat maps by their SMAC name, e.g. ``"3s5z"``; MPE tasks as
``"cooperative_navigation"``, ``"linear_formation"``, ``"polygon_formation"``, ``"confronting_pursuit"``)
and gymnasium ids of their joint layout (one env = one team): ``graphmarl/Combat-<map>-v0`` and
``graphmarl/CooperativeNavigation-v0``, ``graphmarl/LinearFormation-v0``,
``graphmarl/PolygonFormation-v0``, ``graphmarl/ConfrontingPursuit-v0`` (task options such as ``N`` go
to ``gymnasium.make`` as keyword arguments).
"""

import gymnasium

from graphmarl_envs import (
    combat_v0,
    confronting_pursuit_v0,
    cooperative_navigation_v0,
    linear_formation_v0,
    polygon_formation_v0,
)
from graphmarl_envs.batched import BatchedMultiAgentEnv, BatchObs, BatchStep
from graphmarl_envs.combat.batched import CombatBatch
from graphmarl_envs.combat.maps import MAPS
from graphmarl_envs.mpe.formation import LinearFormation, PolygonFormation
from graphmarl_envs.mpe.navigation import CooperativeNavigation
from graphmarl_envs.mpe.pursuit import ConfrontingPursuit
from graphmarl_envs.registry import make_batched, register_batched

__version__ = "0.1.0"


MPE_TASKS = {
    "cooperative_navigation": ("CooperativeNavigation", CooperativeNavigation),
    "linear_formation": ("LinearFormation", LinearFormation),
    "polygon_formation": ("PolygonFormation", PolygonFormation),
    "confronting_pursuit": ("ConfrontingPursuit", ConfrontingPursuit),
}


def _register_gym_id(gym_id: str, name: str) -> None:
    if gym_id not in gymnasium.registry:
        gymnasium.register(gym_id, entry_point="graphmarl_envs.joint:JointEnv", kwargs={"env": name})


def _register_builtin_envs() -> None:
    for map_name in MAPS:
        gym_id = f"graphmarl/Combat-{map_name}-v0"
        register_batched(map_name, CombatBatch, gym_id=gym_id, map_name=map_name)
        _register_gym_id(gym_id, map_name)
    for name, (camel, factory) in MPE_TASKS.items():
        gym_id = f"graphmarl/{camel}-v0"
        register_batched(name, factory, gym_id=gym_id)
        _register_gym_id(gym_id, name)


_register_builtin_envs()

__all__ = [
    "BatchedMultiAgentEnv",
    "BatchObs",
    "BatchStep",
    "CombatBatch",
    "combat_v0",
    "confronting_pursuit_v0",
    "cooperative_navigation_v0",
    "linear_formation_v0",
    "polygon_formation_v0",
    "make_batched",
    "register_batched",
]
