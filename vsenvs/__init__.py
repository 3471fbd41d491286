"""vsenvs: Gymnasium environments for active perception with a camera on a simulated arm.

Importing the package registers the environments listed in :data:`ENV_IDS` (``gym.make("vsenvs/PointDepth-v0")``).
"""

from __future__ import annotations

import gymnasium as gym

__version__ = "0.1.0"

#: (id, entry point, max_episode_steps): the one table every registration and every test loops over.
_ENV_TABLE: tuple[tuple[str, str, int], ...] = (
    ("vsenvs/PointDepth-v0", "vsenvs.envs.point_depth:PointDepthEnv", 150),
    ("vsenvs/SphereRadius-v0", "vsenvs.envs.sphere_radius:SphereRadiusEnv", 150),
    ("vsenvs/CylinderRadius-v0", "vsenvs.envs.cylinder_radius:CylinderRadiusEnv", 150),
    ("vsenvs/PlaneStructure-v0", "vsenvs.envs.plane_structure:PlaneStructureEnv", 150),
    ("vsenvs/IBVSReach-v0", "vsenvs.envs.ibvs_reach:IBVSReachEnv", 250),
    ("vsenvs/ActiveIBVS-v0", "vsenvs.envs.ibvs_reach:ActiveIBVSEnv", 250),
    ("vsenvs/VisualInertialCalib-v0", "vsenvs.envs.visual_inertial:VisualInertialCalibEnv", 800),
)

#: All registered environment ids.
ENV_IDS: tuple[str, ...] = tuple(row[0] for row in _ENV_TABLE)

for _env_id, _entry_point, _steps in _ENV_TABLE:
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry_point, max_episode_steps=_steps)

__all__ = ["ENV_IDS", "__version__"]
