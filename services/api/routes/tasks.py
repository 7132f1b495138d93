from __future__ import annotations

from fastapi import APIRouter, status

from services.api.deps import Control
from services.api.schemas import Restore, TaskCreate

router = APIRouter(prefix="/tasks", tags=["tasks"])


@router.post("", status_code=status.HTTP_201_CREATED, summary="Create and start a learning task")
def create_task(body: TaskCreate, control: Control) -> dict:
    return control.create_task(body.model_dump(exclude_none=True))


@router.get("", summary="All tasks on all live agents")
def list_tasks(control: Control) -> list[dict]:
    return control.list_tasks()


@router.get("/{task_id}", summary="State, steps, episodes and recent success rate of one task")
def get_task(task_id: str, control: Control) -> dict:
    return control.get_task(task_id)


@router.post("/{task_id}/stop", summary="Turn learning off (the robot keeps acting, greedily)")
def stop_task(task_id: str, control: Control) -> dict:
    return control.set_learning(task_id, False)


@router.post("/{task_id}/resume", summary="Turn learning on again")
def resume_task(task_id: str, control: Control) -> dict:
    return control.set_learning(task_id, True)


@router.delete("/{task_id}", summary="Remove the task (and its simulated robot)")
def delete_task(task_id: str, control: Control) -> dict:
    return control.delete_task(task_id)


@router.post("/{task_id}/checkpoints", status_code=status.HTTP_201_CREATED, summary="Write a checkpoint now")
def checkpoint_task(task_id: str, control: Control) -> dict:
    return control.checkpoint(task_id)


@router.post("/{task_id}/restore", summary="Load a checkpoint into the task")
def restore_task(task_id: str, body: Restore, control: Control) -> dict:
    return control.restore(task_id, body.checkpoint_id)
