from __future__ import annotations

from fastapi import APIRouter

from services.api.deps import Control

router = APIRouter(tags=["checkpoints"])


@router.get("/checkpoints", summary="Checkpoints in the agents' checkpoint directories")
def list_checkpoints(control: Control) -> list[dict]:
    return control.checkpoints()
