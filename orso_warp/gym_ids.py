"""Gymnasium ids of the tasks: the shipped ones registered when ``orso_warp`` is imported, a custom task's
when it is registered (``task.register_task``). Only gymnasium is imported here (and only to register):
the env behind an id, ``gym_env.OrsoGymEnv``, is imported by ``gymnasium.make``."""

from __future__ import annotations

SHIPPED_GYM_IDS = {"cartpole": "orso_warp/Cartpole-v0", "ant": "orso_warp/Ant-v0", "humanoid": "orso_warp/Humanoid-v0",
                   "ballbalance": "orso_warp/BallBalance-v0", "allegro_hand": "orso_warp/AllegroHand-v0",
                   "shadow_hand": "orso_warp/ShadowHand-v0", "franka_cabinet": "orso_warp/FrankaCabinet-v0"}


def gym_id(name: str) -> str:
    """A task's gymnasium id: ``orso_warp/`` + the name's "_"-separated parts, each with a capital first
    letter, + ``-v0`` ("reacher2d" -> "orso_warp/Reacher2d-v0", "my_arm" -> "orso_warp/MyArm-v0").
    The shipped tasks keep their published ids (``SHIPPED_GYM_IDS``: "ballbalance" -> BallBalance-v0)."""
    camel = "".join(part[:1].upper() + part[1:] for part in name.split("_"))
    return SHIPPED_GYM_IDS.get(name, f"orso_warp/{camel}-v0")


def register_gym_id(name: str) -> str:
    """Register the task ``name`` with gymnasium under ``gym_id(name)``; returns the id. An id that already
    names another task is an error."""
    import gymnasium as gym

    gid = gym_id(name)
    spec = gym.registry.get(gid)
    if spec is None:
        gym.register(id=gid, entry_point="orso_warp.gym_env:OrsoGymEnv", kwargs={"task": name},
                     disable_env_checker=True)  # the checker expects numpy and a single env  # fmt: skip
    elif spec.kwargs.get("task") != name:
        raise ValueError(f"task {name!r}: its gymnasium id {gid} already names task {spec.kwargs.get('task')!r}")
    return gid
