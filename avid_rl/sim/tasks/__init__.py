"""Composer tasks ``coffee`` (3 stages), ``cup_retrieval`` (5 stages) and ``reach`` (2 stages,
no grasp: coffee's scene without the grasp, for the ladder).

Each task builds the arena, one embodiment (robot *or* human; never both in view) and its
props, exposes a 64x64 ``pixels`` camera observable rendered once per control step, takes
the 4-D action (dx, dy, dz, grip) in [-1, 1], and answers three questions about physics
state that oracles and evaluation use: ``stage_predicates`` (strict success predicate of
every stage, holding *now*), ``privileged_state`` (fixed keys and shapes per task) and
``unrecoverable`` (cup toppled / off the table / out of reach). Initial states are drawn
per episode within ranges, from a named setting (the paper's human interventions).
"""

from __future__ import annotations

from dm_control import composer

from avid_rl.sim.tasks.base import (
    CABINET_POS,
    DEFAULT_WORKSPACE_HIGH,
    DEFAULT_WORKSPACE_LOW,
    EMBODIMENTS,
    LIFT_HEIGHT,
    MACHINE_POS,
    TOPPLED_COS,
    UPRIGHT_COS,
    AvidTask,
    _check_choice,
)
from avid_rl.sim.tasks.coffee import CoffeeTask
from avid_rl.sim.tasks.cup_retrieval import CupRetrievalTask
from avid_rl.sim.tasks.reach import ReachTask

TASKS = {"coffee": CoffeeTask, "cup_retrieval": CupRetrievalTask, "reach": ReachTask}
TASK_NAMES = tuple(TASKS)


def settings_for(task: str, opt_in: bool = True) -> list[str]:
    """Named initial-state settings of ``task`` (``default`` first); ``opt_in=False``
    leaves out those random data uses only when asked (``AvidTask.OPT_IN_SETTINGS``)."""
    _check_choice("task", task, TASK_NAMES)
    cls = TASKS[task]
    return [s for s in cls.SETTINGS if opt_in or s not in cls.OPT_IN_SETTINGS]


def make_task(task: str, **kwargs) -> AvidTask:
    _check_choice("task", task, TASK_NAMES)
    return TASKS[task](**kwargs)


def make_composer_env(task: str = "coffee", embodiment: str = "robot",
                      setting: str = "default", image_size: int = 64,
                      control_timestep: float = 0.05, shadows: bool = False,
                      workspace_low=DEFAULT_WORKSPACE_LOW, workspace_high=DEFAULT_WORKSPACE_HIGH,
                      time_limit: float = float("inf"), random_state=None,
                      physics_timestep: float = 0.005, max_speed: float = 0.6,
                      **task_kwargs) -> composer.Environment:
    """Build the composer environment for ``task`` with one embodiment (see docs/sim.md)."""
    if not (time_limit > 0):
        raise ValueError(f"time_limit must be > 0, got {time_limit}")
    task_obj = make_task(task, embodiment=embodiment, setting=setting, image_size=image_size,
                         control_timestep=control_timestep, physics_timestep=physics_timestep,
                         shadows=shadows, workspace_low=workspace_low,
                         workspace_high=workspace_high, max_speed=max_speed, **task_kwargs)
    return composer.Environment(task_obj, time_limit=time_limit, random_state=random_state,
                                strip_singleton_obs_buffer_dim=True,
                                raise_exception_on_physics_error=False,
                                # every per-episode change is written into physics
                                # (poses, colours), so one compile serves all episodes
                                recompile_mjcf_every_episode=False)


__all__ = ["CABINET_POS", "DEFAULT_WORKSPACE_HIGH", "DEFAULT_WORKSPACE_LOW", "EMBODIMENTS",
           "LIFT_HEIGHT", "MACHINE_POS", "TASKS", "TASK_NAMES", "TOPPLED_COS", "UPRIGHT_COS",
           "AvidTask", "CoffeeTask", "CupRetrievalTask", "ReachTask", "make_composer_env",
           "make_task", "settings_for"]
