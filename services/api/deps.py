"""FastAPI dependencies as Annotated aliases."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from services.api.control import ControlPlane


def get_control(request: Request) -> ControlPlane:
    return request.app.state.control


Control = Annotated[ControlPlane, Depends(get_control)]
