"""PyBullet worlds and sensor preprocessing. Importing `sim` registers the Gymnasium envs."""

from gymnasium.envs.registration import register, registry

_ENVS = {
    "enact/Docking-v0": "sim.docking:DockingEnv",
    "enact/Reaching-v0": "sim.reaching:ReachingEnv",
    "enact/Bricks-v0": "sim.bricks:BrickEnv",
}

for _env_id, _entry_point in _ENVS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry_point)
